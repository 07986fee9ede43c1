#!/usr/bin/env bash
# watch --igtl against the reference OpenIGTLink library: a receiver built
# here on Debian's libopenigtlink (receiver.cpp) unpacks every message with
# the library's own CRC check, while a second client connects and never
# reads (stalled) for the whole acquisition. Checks: every message
# unpacked, no CRC failure; the last lumenmesh_surface is mesh.vtk point by
# point (float32), with a quad per ring pair and node, and its area_mm2
# attribute; the centre line has a point per ring; the status names the
# rings; report.json counts both clients and the snapshots the stalled
# one never took (dropped), while the reading client got every snapshot;
# the run ends although one client never read.
#
#   tests/igtl/check_igtl.sh [OUT_DIR]
#
# Needs: g++, Debian's libopenigtlink-dev (apt-get install -y
# libopenigtlink-dev), python3, and the lumenmesh binary ($LUMENMESH, else
# target/release/lumenmesh).
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
bin=${LUMENMESH:-${CARGO_TARGET_DIR:-$here/target}/release/lumenmesh}
out=${1:-$(mktemp -d)}
mkdir -p "$out"
inc=/usr/include/openigtlink
[ -f "$inc/igtlPolyDataMessage.h" ] || { echo "check_igtl: no $inc (apt-get install -y libopenigtlink-dev)" >&2; exit 2; }
lib=$(dirname "$(ls /usr/lib/libOpenIGTLink.so /usr/lib/*/libOpenIGTLink.so 2>/dev/null | head -1)")
g++ -O1 -o "$out/receiver" "$here/tests/igtl/receiver.cpp" -I"$inc" -L"$lib" -lOpenIGTLink -Wl,-rpath,"$lib"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$bin" phantom urethra --out "$out/src" --width 192 --height 192 --slices 180 --dtype i16 >/dev/null 2>&1
rm -rf "$out/live" "$out/run"
"$bin" watch "$out/live" --out "$out/run" --igtl "$port" 2>"$out/watch.log" &
watch_pid=$!
"$out/receiver" 127.0.0.1 "$port" "$out/points.txt" >"$out/received.json" &
recv_pid=$!
# the stalled client: connects, never reads, holds the socket open
python3 -c "
import socket, sys, time
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
for _ in range(200):
    try:
        s.connect(('127.0.0.1', $port)); break
    except OSError:
        time.sleep(0.05)
time.sleep(60)
" &
stall_pid=$!
sleep 0.5
"$bin" simulate --from "$out/src" --to "$out/live" --rate 25 >/dev/null 2>&1
wait "$watch_pid"
wait "$recv_pid"
kill "$stall_pid" 2>/dev/null || true
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
got = json.load(open(f"{out}/received.json"))
report = json.load(open(f"{out}/run/report.json"))
n = report["nodes_per_ring"]
rings = len(report["rings"])
assert not got["bad"], f"messages that did not unpack or failed their CRC: {got['bad']}"
counts = got["received"]
for dev in ("lumenmesh_surface", "lumenmesh_centerline", "lumenmesh_status"):
    assert counts.get(dev, 0) >= 2, f"{dev}: {counts}"
assert got["surface_points"] == rings * n, (got["surface_points"], rings, n)
assert got["surface_polygons"] == (rings - 1) * n, got["surface_polygons"]
assert got["centerline_points"] == rings, got["centerline_points"]
assert got["attribute"] == "area_mm2", got["attribute"]
assert f"rings out {rings}" in got["status"], got["status"]
lines = open(f"{out}/run/mesh.vtk").read().splitlines()
k = next(i for i, l in enumerate(lines) if l.startswith("POINTS"))
vtk = [tuple(map(float, l.split())) for l in lines[k + 1 : k + 1 + rings * n]]
sent = [tuple(map(float, l.split())) for l in open(f"{out}/points.txt")]
assert len(sent) == len(vtk)
worst = max(abs(a - b) for p, q in zip(sent, vtk) for a, b in zip(p, q))
assert worst < 1e-4 * max(1.0, max(abs(v) for p in vtk for v in p)), f"points differ from mesh.vtk by {worst} mm"
viewer = report["viewer"]
assert viewer["clients"] == 2, viewer
# the stalled client's socket filled: its later snapshots were replaced
# untaken (latest wins), while the reading client got every one
assert viewer["dropped"] >= 1, viewer
assert counts["lumenmesh_surface"] == viewer["snapshots"], (counts, viewer)
print(f"check_igtl: {counts} decoded by libopenigtlink with their CRCs, none bad; last surface "
      f"{got['surface_points']} points = mesh.vtk (max |diff| {worst:.2e} mm), {got['surface_polygons']} quads; "
      f"viewer {viewer} (one client stalled throughout); latency {report['latency_ms']}")
PY
