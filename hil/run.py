#!/usr/bin/env python3
"""Simulated acquisition on two cores: runs `lumenmesh simulate` (the scanner)
and `lumenmesh watch` (the mesher) together, both pinned to cores 0 and 1 with
taskset, for each scenario file, and writes a latency report (JSON) and a plot
of latency over the acquisition (SVG) per scenario into hil/out/NAME/.

    python3 hil/run.py                       # every scenario in hil/scenarios
    python3 hil/run.py hil/scenarios/clinical_50.toml
    python3 hil/run.py --max-pace            # also search the highest pace that holds

Only the Python standard library; builds the release binary first.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release" / "lumenmesh"


def pinned(cmd):
    return (["taskset", "-c", "0,1"] if shutil.which("taskset") else []) + cmd


def pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return xs[round((len(xs) - 1) * q)]


def svg_plot(path, title, series, y_label):
    """A dependency-free line plot: series = [(label, colour, [(x, y), ...])]."""
    w, h, m = 900, 360, 55
    pts = [p for _, _, s in series for p in s]
    if not pts:
        return
    xmax = max(p[0] for p in pts) or 1
    ymax = max(p[1] for p in pts) * 1.1 or 1
    sx = lambda x: m + (w - 2 * m) * x / xmax
    sy = lambda y: h - m - (h - 2 * m) * y / ymax
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{w/2}" y="20" text-anchor="middle" font-size="14">{title}</text>',
           f'<line x1="{m}" y1="{h-m}" x2="{w-m}" y2="{h-m}" stroke="black"/>',
           f'<line x1="{m}" y1="{m}" x2="{m}" y2="{h-m}" stroke="black"/>',
           f'<text x="{w/2}" y="{h-15}" text-anchor="middle">slice index</text>',
           f'<text x="15" y="{h/2}" transform="rotate(-90 15 {h/2})" text-anchor="middle">{y_label}</text>']
    for i in range(6):
        yv = ymax * i / 5
        out.append(f'<text x="{m-5}" y="{sy(yv)+4:.1f}" text-anchor="end">{yv:.1f}</text>')
        out.append(f'<line x1="{m}" y1="{sy(yv):.1f}" x2="{w-m}" y2="{sy(yv):.1f}" stroke="#ddd"/>')
        xv = xmax * i / 5
        out.append(f'<text x="{sx(xv):.1f}" y="{h-m+15}" text-anchor="middle">{xv:.0f}</text>')
    for n, (label, colour, s) in enumerate(series):
        d = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in s)
        out.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" points="{d}"/>')
        out.append(f'<text x="{w-m-5}" y="{m+15*n}" text-anchor="end" fill="{colour}">{label}</text>')
    out.append("</svg>")
    Path(path).write_text("\n".join(out))


def run_scenario(sc, out_root, rate=None, keep=False):
    rate = rate or sc["rate"]
    name = sc["name"] if rate == sc["rate"] else f'{sc["name"]}@{rate:g}'
    work = Path(tempfile.mkdtemp(prefix=f"lumenmesh-hil-{sc['name']}-"))
    src, live, out = work / "source", work / "live", work / "out"
    subprocess.run([str(BIN), "phantom", sc["preset"], "--out", str(src), "--width", str(sc["width"]),
                    "--height", str(sc["height"]), "--slices", str(sc["slices"]), "--spacing", sc["spacing"],
                    "--dtype", sc["dtype"]], check=True, stderr=subprocess.DEVNULL)
    cfg = ["--config", str(ROOT / sc["config"])] if sc.get("config") else []
    watch = subprocess.Popen(pinned([str(BIN), "watch", str(live), "--out", str(out)] + cfg),
                             stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    sim = subprocess.run(pinned([str(BIN), "simulate", "--from", str(src), "--to", str(live), "--rate", str(rate),
                                 "--jitter-ms", str(sc.get("jitter_ms", 0.0))]), stderr=subprocess.PIPE, text=True)
    _, watch_err = watch.communicate(timeout=600)
    wall = time.monotonic() - t0
    if watch.returncode != 0 or sim.returncode != 0:
        raise RuntimeError(f"{name}: watch exit {watch.returncode}, simulate exit {sim.returncode}\n{watch_err}\n{sim.stderr}")
    rep = json.loads((out / "report.json").read_text())
    arrivals = rep["slice_arrival_ms"]
    lat = rep["slice_latency_ms"]
    samples = [x for x in lat if x is not None]
    span_s = (max(arrivals) - min(arrivals)) / 1e3 if len(arrivals) > 1 else 0
    summary = {
        "scenario": name,
        "rate_slices_per_s": rate,
        "slices_in": rep["slices"],
        "slices_expected": sc["slices"],
        "rings": len(rep["rings"]),
        "latency_ms": {"p50": pct(samples, 0.5), "p90": pct(samples, 0.9), "p99": pct(samples, 0.99),
                       "max": max(samples) if samples else None},
        "lag_slices": rep["lag_slices"],
        "throughput_slices_per_s": (len(arrivals) - 1) / span_s if span_s > 0 else None,
        "tail_ms": rep["tail_ms"],
        "stage_total_ms": rep["stage_ms"],
        "stage_per_slice_ms": rep["stage_per_slice_ms"],
        "cpu_ms": rep["cpu_ms"],
        "peak_rss_mib": rep["peak_rss_mib"],
        "wall_s": wall,
        "simulator": sim.stderr.strip().splitlines()[-1] if sim.stderr.strip() else "",
    }
    dest = out_root / name
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "latency.json").write_text(json.dumps({"summary": summary, "slice_latency_ms": lat,
                                                   "slice_arrival_ms": arrivals}, indent=1))
    pts = [(k, v) for k, v in enumerate(lat) if v is not None]
    stages = rep.get("slice_stage_ms", [])
    smooth = [(k, v[0]) for k, v in enumerate(stages)]
    track = [(k, v[1]) for k, v in enumerate(stages)]
    svg_plot(dest / "latency.svg", f"{name}: per-slice latency (arrival → last ring emitted) and stage times", [
        ("latency ms", "#1f5fbf", pts), ("tracking ms", "#d62728", track), ("smoothing ms", "#2ca02c", smooth)], "ms")
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    return summary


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
    if "tail_ms" in exp and s["tail_ms"] > exp["tail_ms"]:
        fails.append(f"tail {s['tail_ms']:.0f} ms > {exp['tail_ms']}")
    if "rss_within_of" in exp and exp["rss_within_of"] in done:
        base = done[exp["rss_within_of"]]["peak_rss_mib"]
        ratio = s["peak_rss_mib"] / base
        s["rss_ratio_to_" + exp["rss_within_of"]] = ratio
        if ratio > exp.get("rss_ratio_max", 1.1):
            fails.append(f"peak RSS {s['peak_rss_mib']:.0f} MiB is {ratio:.2f}× {exp['rss_within_of']}")
    return fails


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--out", default=str(ROOT / "hil" / "out"))
    ap.add_argument("--max-pace", action="store_true", help="search the highest pace at which throughput_300 holds")
    args = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    files = [Path(p) for p in args.scenarios] or sorted((ROOT / "hil" / "scenarios").glob("*.toml"))
    # memory baselines first
    files.sort(key=lambda p: (0 if "150." in p.name else 1, p.name))
    out_root = Path(args.out)
    done, failed = {}, False
    for f in files:
        sc = tomllib.loads(f.read_text())
        s = run_scenario(sc, out_root)
        done[sc["name"]] = s
        fails = check(sc, s, done)
        s["failures"] = fails
        failed |= bool(fails)
        print(json.dumps(s, indent=1))
        print(f"{sc['name']}: {'PASS' if not fails else 'FAIL: ' + '; '.join(fails)}", file=sys.stderr)
    if args.max_pace:
        sc = tomllib.loads((ROOT / "hil" / "scenarios" / "throughput_300.toml").read_text())
        best = None
        for rate in [300, 400, 500, 600, 800, 1000, 1200]:
            s = run_scenario(sc, out_root, rate=float(rate))
            ok = not check(sc, s, done)
            print(f"pace {rate}/s: p99 {s['latency_ms']['p99']:.1f} ms, throughput {s['throughput_slices_per_s']:.0f}/s, {'holds' if ok else 'falls behind'}", file=sys.stderr)
            if not ok:
                break
            best = rate
        print(json.dumps({"max_pace_slices_per_s": best}), file=sys.stderr)
    (out_root / "summary.json").write_text(json.dumps(done, indent=1))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
