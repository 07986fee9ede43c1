#!/usr/bin/env bash
# The live page (`watch --metrics`) in headless Chromium during a simulated
# acquisition: the page is loaded while the slices arrive, a screenshot is
# taken (live_page.png), and the page's own DOM, once its script has run,
# must plot the slices that arrived so far: its latency curve holds at
# least one point and no more than the slices the run reports, and fewer
# than the study has (the run was not over).
#
#   tests/live_page/check_chromium.sh [OUT_DIR]
#
# Needs: Debian's chromium (apt-get install -y chromium), python3, and the
# lumenmesh binary ($LUMENMESH, else target/release/lumenmesh under
# $CARGO_TARGET_DIR or the checkout).
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
bin=${LUMENMESH:-${CARGO_TARGET_DIR:-$here/target}/release/lumenmesh}
out=${1:-$(mktemp -d)}
mkdir -p "$out"
browser=$(command -v chromium || command -v chromium-browser || true)
[ -n "$browser" ] || { echo "check_chromium: no chromium (apt-get install -y chromium)" >&2; exit 2; }
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
# 24 s of acquisition at 25 slices/s: two cold Chromium starts (screenshot,
# then the DOM) must both fall inside it, and a cold start on a fresh CI
# machine took over 6 s (150 slices ended before the DOM was read)
slices=600
"$bin" phantom urethra --out "$out/src" --width 96 --height 96 --slices $slices >/dev/null 2>&1
rm -rf "$out/live" "$out/run"
"$bin" watch "$out/live" --out "$out/run" --metrics "$port" 2>"$out/watch.log" &
watch_pid=$!
"$bin" simulate --from "$out/src" --to "$out/live" --rate 25 >/dev/null 2>&1 &
sim_pid=$!
sleep 2.5
flags=(--headless --no-sandbox --disable-gpu --disable-dev-shm-usage --virtual-time-budget=2000)
"$browser" "${flags[@]}" --window-size=960,720 --screenshot="$out/live_page.png" "http://127.0.0.1:$port/" >/dev/null 2>&1
"$browser" "${flags[@]}" --dump-dom "http://127.0.0.1:$port/" >"$out/dom.html" 2>/dev/null
wait "$sim_pid"
wait "$watch_pid"
python3 - "$out" "$slices" <<'PY'
import json, re, sys
out, total = sys.argv[1], int(sys.argv[2])
dom = open(f"{out}/dom.html").read()
m = re.search(r'id="latency-line"[^>]*data-points="(\d+)"|data-points="(\d+)"[^>]*id="latency-line"', dom)
assert m, "the latency curve is not in the page's DOM"
points = int(m.group(1) or m.group(2))
shown = int(re.search(r'id="slices">(\d+)<', dom).group(1))
report = json.load(open(f"{out}/run/report.json"))
png = open(f"{out}/live_page.png", "rb").read()
assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000, "no screenshot"
assert 1 <= points <= report["slices"], (points, report["slices"])
assert 1 <= shown < total, f"the page shows {shown} slices in of {total}: not taken during the acquisition"
assert points <= shown, (points, shown)
print(f"check_chromium: live page during the acquisition: {shown} slices in, {points} latency points plotted; "
      f"screenshot {out}/live_page.png ({len(png)} bytes); the run ended with {report['slices']} slices")
PY
