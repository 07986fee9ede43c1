#!/usr/bin/env python3
"""Simulated acquisition on two cores: runs `lumenmesh simulate` (the scanner)
and `lumenmesh watch` (the mesher) together, both pinned to cores 0 and 1 with
taskset, for each scenario file, and writes a latency report (JSON) and a plot
of latency over the acquisition and of the watch process's resident memory
over time (SVG) per scenario into hil/out/NAME/.

    python3 hil/run.py                       # every scenario in hil/scenarios
    python3 hil/run.py hil/scenarios/clinical_50.toml
    python3 hil/run.py --max-pace            # also search the highest pace that holds

Only the Python standard library; builds the release binary first.
"""
import argparse
import bisect
import json
import os
import socket
import urllib.request
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# the binary: $LUMENMESH (not built: another build to compare with), else
# the one cargo builds (CARGO_TARGET_DIR, where set, moves it)
BIN = Path(os.environ.get("LUMENMESH") or
           Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "lumenmesh")
# A pace of the --max-pace search holds only if the simulator wrote at
# least this share of it (and watch kept up).
PACE_KEPT = 0.97
# How often the watch process's VmRSS is sampled, s.
RSS_SAMPLE_S = 0.1
# A scenario during which the hypervisor took at least this share of the
# cores' time (steal) gets a warning beside its verdict, %.
STEAL_WARN_PCT = 5.0


def pinned(cmd):
    return (["taskset", "-c", "0,1"] if shutil.which("taskset") else []) + cmd


def pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return xs[round((len(xs) - 1) * q)]


def svg_panel(top, title, series, x_label, y_label, w=900, h=360, m=55):
    """One line plot, its top edge at y = top: series = [(label, colour, [(x, y), ...])]."""
    pts = [p for _, _, s in series for p in s]
    if not pts:
        return []
    xmax = max(p[0] for p in pts) or 1
    ymax = max(p[1] for p in pts) * 1.1 or 1
    sx = lambda x: m + (w - 2 * m) * x / xmax
    sy = lambda y: top + h - m - (h - 2 * m) * y / ymax
    out = [f'<text x="{w/2}" y="{top+20}" text-anchor="middle" font-size="14">{title}</text>',
           f'<line x1="{m}" y1="{top+h-m}" x2="{w-m}" y2="{top+h-m}" stroke="black"/>',
           f'<line x1="{m}" y1="{top+m}" x2="{m}" y2="{top+h-m}" stroke="black"/>',
           f'<text x="{w/2}" y="{top+h-15}" text-anchor="middle">{x_label}</text>',
           f'<text x="15" y="{top+h/2}" transform="rotate(-90 15 {top+h/2})" text-anchor="middle">{y_label}</text>']
    for i in range(6):
        yv = ymax * i / 5
        out.append(f'<text x="{m-5}" y="{sy(yv)+4:.1f}" text-anchor="end">{yv:.1f}</text>')
        out.append(f'<line x1="{m}" y1="{sy(yv):.1f}" x2="{w-m}" y2="{sy(yv):.1f}" stroke="#ddd"/>')
        xv = xmax * i / 5
        out.append(f'<text x="{sx(xv):.1f}" y="{top+h-m+15}" text-anchor="middle">{xv:.{0 if xmax >= 10 else 1}f}</text>')
    for n, (label, colour, s) in enumerate(series):
        d = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in s)
        out.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" points="{d}"/>')
        out.append(f'<text x="{w-m-5}" y="{top+m+15*n}" text-anchor="end" fill="{colour}">{label}</text>')
    return out


def svg_plot(path, panels, w=900, h=360):
    """A dependency-free SVG of line plots stacked vertically: panels =
    [(title, series, x_label, y_label)], see svg_panel."""
    top, body = 0, []
    for title, series, x_label, y_label in panels:
        part = svg_panel(top, title, series, x_label, y_label, w, h)
        if part:
            body += part
            top += h
    if not body:
        return
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{top}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{top}" fill="white"/>'] + body + ["</svg>"]
    Path(path).write_text("\n".join(out))


def sample_rss(pid, samples, stop, t0):
    """Appends (seconds since t0, VmRSS MiB) of process pid every RSS_SAMPLE_S
    until stop is set or the process is gone."""
    status = Path(f"/proc/{pid}/status")
    while not stop.is_set():
        try:
            text = status.read_text()
        except OSError:
            return
        line = next((l for l in text.splitlines() if l.startswith("VmRSS:")), None)
        if line is None:  # a zombie: exited, not yet reaped
            return
        samples.append((time.monotonic() - t0, int(line.split()[1]) / 1024))
        stop.wait(RSS_SAMPLE_S)


def rss_over_time(samples, emitted_ms):
    """Summary of the RSS samples: extremes (all, and `steady`: the samples
    while 10 % to 90 % of the rings were out, start-up and the final report
    left out); the largest RSS of the second half of the run against the first
    half's (`growth`: 1.0 is flat, memory that grows with the study makes it
    larger); and the least-squares slope of the steady samples' RSS against
    the rings emitted so far, MiB per 1,000 rings."""
    if not samples:
        return None
    half = samples[-1][0] / 2
    first = [r for t, r in samples if t <= half] or [samples[0][1]]
    second = [r for t, r in samples if t > half] or [samples[-1][1]]
    emitted = sorted(emitted_ms)
    n = len(emitted)
    pts = [(bisect.bisect_right(emitted, t * 1e3), r) for t, r in samples]
    pts = [(k, r) for k, r in pts if 0.1 * n <= k <= 0.9 * n]
    slope = None
    if len(pts) >= 3:
        mk, mr = sum(k for k, _ in pts) / len(pts), sum(r for _, r in pts) / len(pts)
        var = sum((k - mk) ** 2 for k, _ in pts)
        if var > 0:
            slope = 1e3 * sum((k - mk) * (r - mr) for k, r in pts) / var
    return {"interval_s": RSS_SAMPLE_S, "samples": len(samples),
            "min_mib": min(r for _, r in samples), "max_mib": max(r for _, r in samples),
            "first_half_max_mib": max(first), "second_half_max_mib": max(second),
            "steady_min_mib": min((r for _, r in pts), default=None),
            "steady_max_mib": max((r for _, r in pts), default=None),
            "growth": max(second) / max(first), "mib_per_1000_rings": slope}


def completeness(sc, rep, live, out, sim_written):
    """Whether every slice the simulator wrote was consumed by watch and every
    ring reported is in the ring log exactly once, indices 0..n-1."""
    n = sc["slices"]
    arrivals = rep["slice_arrival_ms"]
    problems = []
    files = sum(1 for _ in live.glob("slice_*.raw"))
    if sim_written is not None and sim_written != n:
        problems.append(f"simulator wrote {sim_written} slices, scenario has {n}")
    if files != n:
        problems.append(f"{files} slice files in the live folder, scenario has {n}")
    if rep["slices"] != n:
        problems.append(f"report.json slices {rep['slices']} != {n}")
    if len(arrivals) != n:
        problems.append(f"{len(arrivals)} slice arrivals != {n}")
    missing = [k for k, a in enumerate(arrivals) if a is None]
    if missing:
        problems.append(f"{len(missing)} slices never arrived (first {missing[0]})")
    # The ring log: one JSON object per line; only `index` is used (lines may
    # gain fields, e.g. a checksum).
    log_idx, bad = [], 0
    with open(out / "rings.jsonl", encoding="utf-8") as f:
        for line in f:
            try:
                log_idx.append(json.loads(line)["index"])
            except (ValueError, KeyError, TypeError):
                bad += 1
    rings = len(rep["rings"])
    if bad:
        problems.append(f"{bad} unreadable ring log lines")
    if len(log_idx) + bad != rings:
        problems.append(f"ring log holds {len(log_idx) + bad} lines, report.json {rings} rings")
    dups = len(log_idx) - len(set(log_idx))
    if dups:
        problems.append(f"{dups} duplicate ring indices in the log")
    if set(log_idx) != set(range(len(set(log_idx)))):
        gaps = sorted(set(range(max(log_idx, default=-1) + 1)) - set(log_idx))
        problems.append(f"ring indices not contiguous from 0 ({len(gaps)} missing, first {gaps[:1]})")
    if log_idx != sorted(log_idx):
        problems.append("ring log not in index order")
    if [r["index"] for r in rep["rings"]] != list(range(rings)):
        problems.append("report.json ring indices are not 0..n-1")
    return {"slice_files": files, "simulator_written": sim_written, "slices_consumed": rep["slices"],
            "slice_arrivals": len(arrivals) - len(missing), "rings_report": rings,
            "ring_log_lines": len(log_idx) + bad, "ring_index_max": max(log_idx, default=None),
            "problems": problems}


def cpu_times():
    """The machine's aggregate CPU times from /proc/stat's `cpu` line (user,
    nice, system, idle, iowait, irq, softirq, steal, in clock ticks), or
    None where there is no /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    return [int(x) for x in fields[1:9]]


def steal_pct(before, after):
    """The share of the cores' time the hypervisor gave to other guests
    between two `cpu_times()` (the `st` column of vmstat), in %."""
    if before is None or after is None:
        return None
    d = [b - a for a, b in zip(before, after)]
    total = sum(d)
    return 100.0 * d[7] / total if total > 0 else None


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def igtl_reader(port, counts, stop, stall=False):
    """An OpenIGTLink client: reads every message whole (58-byte header,
    then its body) and counts them per device; with `stall`, connects and
    never reads."""
    s = socket.socket()
    for _ in range(400):
        try:
            s.connect(("127.0.0.1", port))
            break
        except OSError:
            time.sleep(0.025)
    if stall:
        stop.wait()
        s.close()
        return
    def exact(n):
        buf = bytearray(n)
        view, got = memoryview(buf), 0
        while got < n:
            k = s.recv_into(view[got:], n - got)
            if k == 0:
                return None
            got += k
        return bytes(buf)
    while True:
        head = exact(58)
        if head is None:
            break
        device = head[14:34].rstrip(b"\0").decode()
        size = int.from_bytes(head[42:50], "big")
        if exact(size) is None:
            break
        counts[device] = counts.get(device, 0) + 1
    s.close()


def scraper(port, scrapes, stop):
    """Scrapes /metrics once a second while the run lasts."""
    while not stop.wait(1.0):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as r:
                if r.status == 200 and b"lumenmesh_slices_in_total" in r.read():
                    scrapes.append(time.monotonic())
        except OSError:
            pass


def chromium():
    """Headless Chromium's executable on this machine, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(port, path):
    """The live page in headless Chromium, if there is one."""
    browser = chromium()
    if not browser:
        return None
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                    "--virtual-time-budget=1500", "--window-size=960,720", f"--screenshot={path}",
                    f"http://127.0.0.1:{port}/"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=60)
    return str(path) if Path(path).is_file() else None


def run_scenario(sc, out_root, rate=None, keep=False):
    rate = rate or sc["rate"]
    name = sc["name"] if rate == sc["rate"] else f'{sc["name"]}@{rate:g}'
    work = Path(tempfile.mkdtemp(prefix=f"lumenmesh-hil-{sc['name']}-"))
    src, live, out = work / "source", work / "live", work / "out"
    subprocess.run([str(BIN), "phantom", sc["preset"], "--out", str(src), "--width", str(sc["width"]),
                    "--height", str(sc["height"]), "--slices", str(sc["slices"]), "--spacing", sc["spacing"],
                    "--dtype", sc["dtype"]], check=True, stderr=subprocess.DEVNULL)
    # the study just written is still being written back: flush it now, so
    # that the kernel's write-back does not share the two cores with the
    # acquisition measured next
    os.sync()
    cfg = ["--config", str(ROOT / sc["config"])] if sc.get("config") else []
    viewer = sc.get("viewer", False)
    dest = out_root / name
    dest.mkdir(parents=True, exist_ok=True)
    if viewer:
        igtl_port, metrics_port = free_port(), free_port()
        cfg += ["--igtl", str(igtl_port), "--metrics", str(metrics_port)]
    watch = subprocess.Popen(pinned([str(BIN), "watch", str(live), "--out", str(out)] + cfg),
                             stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    cpu0 = cpu_times()
    side, side_stop, igtl_counts, scrapes, shot = [], threading.Event(), {}, [], [None]
    if viewer:
        side.append(threading.Thread(target=igtl_reader, args=(igtl_port, igtl_counts, side_stop), daemon=True))
        if sc.get("stalled_client", False):
            side.append(threading.Thread(target=igtl_reader, args=(igtl_port, {}, side_stop, True), daemon=True))
        side.append(threading.Thread(target=scraper, args=(metrics_port, scrapes, side_stop), daemon=True))
        if sc.get("screenshot", False):
            # the live page half-way through the acquisition (Chromium's
            # start-up competes for the two cores: a scenario of its own)
            delay = 0.5 * sc["slices"] / rate
            side.append(threading.Thread(target=lambda: (time.sleep(delay), shot.__setitem__(
                0, screenshot(metrics_port, dest / "live_page.png"))), daemon=True))
        for t in side:
            t.start()
    # taskset execs the command: watch.pid is lumenmesh's own pid.
    rss, rss_stop = [], threading.Event()
    sampler = threading.Thread(target=sample_rss, args=(watch.pid, rss, rss_stop, t0), daemon=True)
    sampler.start()
    sim = subprocess.run(pinned([str(BIN), "simulate", "--from", str(src), "--to", str(live), "--rate", str(rate),
                                 "--jitter-ms", str(sc.get("jitter_ms", 0.0))]), stderr=subprocess.PIPE, text=True)
    try:
        _, watch_err = watch.communicate(timeout=600)
    finally:
        rss_stop.set()
        sampler.join()
        side_stop.set()
        for t in side:
            t.join(timeout=70)
    wall = time.monotonic() - t0
    host_steal = steal_pct(cpu0, cpu_times())
    if watch.returncode != 0 or sim.returncode != 0:
        raise RuntimeError(f"{name}: watch exit {watch.returncode}, simulate exit {sim.returncode}\n{watch_err}\n{sim.stderr}")
    rep = json.loads((out / "report.json").read_text())
    arrivals = rep["slice_arrival_ms"]
    arrived = [a for a in arrivals if a is not None]
    lat = rep["slice_latency_ms"]
    samples = [x for x in lat if x is not None]
    span_s = (max(arrived) - min(arrived)) / 1e3 if len(arrived) > 1 else 0
    # The mesher's own pace: slices from the first arrival to the last ring
    # emitted (at full speed the arrivals are the simulator's pace, not this).
    last_emit = max((r["emitted_ms"] for r in rep["rings"]), default=None)
    mesh_span_s = (last_emit - min(arrived)) / 1e3 if arrived and last_emit is not None else 0
    # The mesher's pace over the steady part, the slices from 10 % to 90 %
    # of the acquisition: the time from the first's result to the last's.
    # Latency counts from arrival, so a mesher that keeps up finishes them
    # at the arrivals' pace and one that falls behind at its own, slower
    # one (its queue, and the latency, growing all along); start-up and
    # the last slices' burst of rings are left out.
    steady = [k for k, v in enumerate(lat) if v is not None and arrivals[k] is not None
              and 0.1 * len(arrivals) <= k <= 0.9 * len(arrivals)]
    steady_mesh = None
    if len(steady) > 1:
        first, last = steady[0], steady[-1]
        span_ms = (arrivals[last] + lat[last]) - (arrivals[first] + lat[first])
        if span_ms > 0:
            steady_mesh = (last - first) / (span_ms / 1e3)
    sim_line = sim.stderr.strip().splitlines()[-1] if sim.stderr.strip() else ""
    m = re.match(r"simulate: (\d+) slices in ([\d.]+) ms \(([\d.]+) slices/s\)", sim_line)
    sim_written = int(m.group(1)) if m else None
    complete = completeness(sc, rep, live, out, sim_written)
    summary = {
        "scenario": name,
        "rate_slices_per_s": rate,
        "slices_in": rep["slices"],
        "slices_expected": sc["slices"],
        "rings": len(rep["rings"]),
        "discarded": len(rep["discarded"]),
        "ended": rep["ended"],
        "latency_ms": {"p50": pct(samples, 0.5), "p90": pct(samples, 0.9), "p99": pct(samples, 0.99),
                       "max": max(samples) if samples else None},
        "lag_slices": rep["lag_slices"],
        "start_lag_slices": rep.get("start_lag_slices"),
        "steady_lag_slices": rep.get("steady_lag_slices"),
        "throughput_slices_per_s": (len(arrived) - 1) / span_s if span_s > 0 else None,
        "mesh_throughput_slices_per_s": len(arrived) / mesh_span_s if mesh_span_s > 0 else None,
        "steady_mesh_throughput_slices_per_s": steady_mesh,
        "simulator_slices_per_s": float(m.group(3)) if m else None,
        "tail_ms": rep["tail_ms"],
        "stage_total_ms": rep["stage_ms"],
        "stage_per_slice_ms": rep["stage_per_slice_ms"],
        "cpu_ms": rep["cpu_ms"],
        "peak_rss_mib": rep["peak_rss_mib"],
        "rss_over_time": rss_over_time(rss, [r["emitted_ms"] for r in rep["rings"]]),
        "complete": complete,
        "total_ms": rep["total_ms"],
        "wall_s": wall,
        "host_steal_pct": host_steal,
        "simulator": sim_line,
        "viewer": {"igtl_messages": igtl_counts, "metrics_scrapes": len(scrapes), "live_page_png": shot[0],
                   "report": rep.get("viewer")} if viewer else None,
    }
    (dest / "latency.json").write_text(json.dumps({"summary": summary, "slice_latency_ms": lat,
                                                   "slice_arrival_ms": arrivals,
                                                   "rss_mib": [[round(t, 3), r] for t, r in rss]}, indent=1))
    # watch's own report beside the summary: per-slice stage times, rings
    shutil.copy(out / "report.json", dest / "report.json")
    pts = [(k, v) for k, v in enumerate(lat) if v is not None]
    stages = rep.get("slice_stage_ms", [])
    smooth = [(k, v[0]) for k, v in enumerate(stages)]
    track = [(k, v[1]) for k, v in enumerate(stages)]
    svg_plot(dest / "latency.svg", [
        (f"{name}: per-slice latency (arrival → last ring emitted) and stage times",
         [("latency ms", "#1f5fbf", pts), ("tracking ms", "#d62728", track), ("smoothing ms", "#2ca02c", smooth)],
         "slice index", "ms"),
        (f"{name}: resident memory of watch (VmRSS every {RSS_SAMPLE_S:g} s; peak {rep['peak_rss_mib'] or 0:.1f} MiB)",
         [("RSS MiB", "#9467bd", rss)], "time since watch started, s", "MiB")])
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    return summary


def warn_steal(s):
    """Say so when the host took a noticeable share of the cores during a
    scenario: its latency then tells of the host more than of watch."""
    steal = s.get("host_steal_pct")
    if steal is not None and steal >= STEAL_WARN_PCT:
        print(f"{s['scenario']}: warning: the host took {steal:.0f} % of the cores' time during the run "
              f"(steal, /proc/stat): its latency says more of the host than of watch", file=sys.stderr)


def check(sc, s, done):
    exp = sc.get("expect", {})
    fails = []
    if s["slices_in"] != s["slices_expected"]:
        fails.append(f"slices {s['slices_in']} != {s['slices_expected']}")
    lat = s["latency_ms"]
    for key, val in [("p99_ms", lat["p99"]), ("max_ms", lat["max"])]:
        if key in exp and (val is None or val > exp[key]):
            fails.append(f"{key} {val} > {exp[key]}")
    if "lag_slices" in exp and s["lag_slices"] > exp["lag_slices"]:
        fails.append(f"lag {s['lag_slices']} > {exp['lag_slices']}")
    for key in ("start_lag_slices", "steady_lag_slices"):
        if key in exp and (s[key] is None or s[key] > exp[key]):
            fails.append(f"{key} {s[key]} > {exp[key]}")
    if "tail_ms" in exp and s["tail_ms"] > exp["tail_ms"]:
        fails.append(f"tail {s['tail_ms']:.0f} ms > {exp['tail_ms']}")
    if "rss_within_of" in exp:
        if exp["rss_within_of"] in done:
            base = done[exp["rss_within_of"]]["peak_rss_mib"]
            ratio = s["peak_rss_mib"] / base
            s["rss_ratio_to_" + exp["rss_within_of"]] = ratio
            if ratio > exp.get("rss_ratio_max", 1.1):
                fails.append(f"peak RSS {s['peak_rss_mib']:.1f} MiB is {ratio:.2f}× {exp['rss_within_of']}'s "
                             f"{base:.1f} MiB (max {exp.get('rss_ratio_max', 1.1)})")
        else:
            print(f"{sc['name']}: warning: baseline {exp['rss_within_of']} not run, RSS ratio not checked",
                  file=sys.stderr)
    if "rss_slope_max_mib_per_1000_rings" in exp:
        slope = (s["rss_over_time"] or {}).get("mib_per_1000_rings")
        if slope is None or slope > exp["rss_slope_max_mib_per_1000_rings"]:
            fails.append(f"RSS grew {slope} MiB per 1,000 rings over the steady part "
                         f"(max {exp['rss_slope_max_mib_per_1000_rings']})")
    if exp.get("complete"):
        fails += s["complete"]["problems"]
    if sc.get("viewer") and sc.get("screenshot") and not (s["viewer"] or {}).get("live_page_png"):
        browser = chromium()
        fails.append("no live_page.png: " + (f"{browser} --headless --screenshot made none" if browser else
                                             "no headless Chromium (`chromium`) on this machine"))
    return fails


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--out", default=str(ROOT / "hil" / "out"))
    ap.add_argument("--max-pace", action="store_true", help="search the highest pace at which throughput_300 holds")
    args = ap.parse_args()
    if not os.environ.get("LUMENMESH"):
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    files = [Path(p) for p in args.scenarios] or sorted((ROOT / "hil" / "scenarios").glob("*.toml"))
    scenarios = [tomllib.loads(f.read_text()) for f in files]
    # memory baselines (what an rss_within_of names) first
    baselines = {sc.get("expect", {}).get("rss_within_of") for sc in scenarios}
    scenarios.sort(key=lambda sc: (0 if sc["name"] in baselines else 1, sc["name"]))
    out_root = Path(args.out)
    done, failed = {}, False
    for sc in scenarios:
        s = run_scenario(sc, out_root)
        done[sc["name"]] = s
        fails = check(sc, s, done)
        s["failures"] = fails
        # the summary in latency.json with what the checks added
        lj = out_root / s["scenario"] / "latency.json"
        d = json.loads(lj.read_text())
        d["summary"] = s
        lj.write_text(json.dumps(d, indent=1))
        failed |= bool(fails)
        print(json.dumps(s, indent=1))
        warn_steal(s)
        print(f"{sc['name']}: {'PASS' if not fails else 'FAIL: ' + '; '.join(fails)}", file=sys.stderr)
    if args.max_pace:
        sc = tomllib.loads((ROOT / "hil" / "scenarios" / "throughput_300.toml").read_text())
        best = None
        for rate in [300, 400, 500, 600, 800, 1000, 1200, 1500, 2000]:
            s = run_scenario(sc, out_root, rate=float(rate))
            fails = check(sc, s, done)
            # the pace was asked of the simulator: where it could not write
            # that fast beside watch on the two cores, the acquisition ran
            # slower, and keeping up with it says nothing of this pace
            sim_rate = s.get("simulator_slices_per_s") or 0.0
            if sim_rate < PACE_KEPT * rate:
                fails.append(f"the simulator wrote {sim_rate:.0f} slices/s, not {rate}")
            # keeping up: the p99 bound alone passes a mesher whose queue
            # grows all along a run too short to reach it
            steady = s.get("steady_mesh_throughput_slices_per_s") or 0.0
            if steady < PACE_KEPT * sim_rate:
                fails.append(f"watch finished the steady slices at {steady:.0f}/s, "
                             f"behind the {sim_rate:.0f}/s they arrived at")
            ok = not fails
            steal = s.get("host_steal_pct")
            print(f"pace {rate}/s: p99 {s['latency_ms']['p99']:.1f} ms, simulator {sim_rate:.0f}/s, "
                  f"throughput {s['throughput_slices_per_s']:.0f}/s, steady mesh {steady:.0f}/s, "
                  + (f"host steal {steal:.0f} %, " if steal is not None else "") +
                  f"{'holds' if ok else 'falls behind: ' + '; '.join(fails)}", file=sys.stderr)
            if not ok:
                break
            best = rate
        print(json.dumps({"max_pace_slices_per_s": best}), file=sys.stderr)
    (out_root / "summary.json").write_text(json.dumps(done, indent=1))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
