#!/usr/bin/env python3
"""The batch run on one core against kimimaro's TEASAR skeletonisation of
the same volume on the same core, side by side in one run.

    python3 hil/vs_kimimaro.py [--runs 3] [--core 0] [--out hil/out/vs_kimimaro] [--check]

Writes the paper-size urethra study once (`lumenmesh phantom urethra`,
286 × 286 × 151 i16 CT at 0.6 × 0.6 × 1.0 mm: the size of the paper's
151 slices of 286 × 286 pixels), then alternately, --runs times each:
`taskset -c CORE lumenmesh mesh STUDY` (the whole batch run: wall and CPU
time of the process, and its report's stage totals) and
`taskset -c CORE python hil/kimimaro_run.py STUDY` (loads the same slice
files, thresholds them with series.toml's threshold, skeletonises with
kimimaro, parallel = 1). Reports the medians and the ratio lumenmesh /
kimimaro against the skeletonisation alone and against load + threshold +
skeletonisation; writes OUT/vs_kimimaro.json.

kimimaro (pinned, KIMIMARO_VERSION) is installed from PyPI into a venv
under hil/out on the first run. Builds the release binary first; the binary
is $LUMENMESH, else $CARGO_TARGET_DIR/release/lumenmesh, else
target/release/lumenmesh. --check exits non-zero when the ratio against
the skeletonisation passes GOAL_RATIO. Standard library only.
"""
import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KIMIMARO_VERSION = "5.8.5"
# The goal of the comparison: the batch run at most this multiple of the
# skeletonisation alone.
GOAL_RATIO = 0.7
# The study: the paper's size; the urethra phantom's CT (its series.toml
# carries the lumen threshold).
STUDY = {"preset": "urethra", "width": 286, "height": 286, "slices": 151, "spacing": "0.6,0.6,1.0",
         "dtype": "i16"}
# TEASAR for a tube of about 3 mm radius, in mm (kimimaro's physical units
# are those of the anisotropy): the rolling ball invalidates scale × the
# distance to the wall + const around each path vertex, so a wall bump
# shorter than about a radius does not grow a branch.
TEASAR = {"scale": 1.5, "const_mm": 3.0, "dust_voxels": 1000}


def binary():
    if os.environ.get("LUMENMESH"):
        return Path(os.environ["LUMENMESH"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target / "release" / "lumenmesh"


def venv_python(out_root):
    """The venv's python with kimimaro KIMIMARO_VERSION, made on first use."""
    venv = out_root / "kimimaro-venv"
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    have = subprocess.run([str(py), "-c", "from importlib.metadata import version; print(version('kimimaro'))"],
                          capture_output=True, text=True)
    if have.returncode != 0 or have.stdout.strip() != KIMIMARO_VERSION:
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", f"kimimaro=={KIMIMARO_VERSION}"], check=True)
    return py


def pinned(core, cmd):
    return ["taskset", "-c", str(core)] + cmd


def timed(cmd, **kw):
    """Runs cmd to its end: (completed process, wall s, CPU s of the child,
    user + system). taskset execs the command, so the child is the program."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, **kw)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        raise RuntimeError(f"{cmd[2:4]} exit {done.returncode}\n{getattr(done, 'stderr', '')}")
    return done, wall, cpu


def lumenmesh_run(bin_, core, series, out):
    shutil.rmtree(out, ignore_errors=True)
    _, wall, cpu = timed(pinned(core, [str(bin_), "mesh", str(series), "--out", str(out)]),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rep = json.loads((out / "report.json").read_text())
    return {"wall_s": wall, "cpu_s": cpu, "report_total_ms": rep["total_ms"], "report_cpu_ms": rep["cpu_ms"],
            "stage_ms": rep["stage_ms"], "tracking": rep["tracking"], "rings": len(rep["rings"]),
            "centerline_length_mm": rep["centerline_length_mm"], "peak_rss_mib": rep["peak_rss_mib"]}


def kimimaro_run(py, core, series):
    cmd = [str(py), str(ROOT / "hil" / "kimimaro_run.py"), str(series), "--scale", str(TEASAR["scale"]),
           "--const-mm", str(TEASAR["const_mm"]), "--dust", str(TEASAR["dust_voxels"])]
    done, wall, cpu = timed(pinned(core, cmd), capture_output=True, text=True)
    res = json.loads(done.stdout)
    res["process"] = {"wall_s": wall, "cpu_s": cpu}
    return res


def median(xs):
    return statistics.median(xs)


def summarise(lm, km, args):
    """Medians of both sides, the ratios, the stage totals."""
    lm_wall, lm_cpu = median([r["wall_s"] for r in lm]), median([r["cpu_s"] for r in lm])
    sk_wall, sk_cpu = median([r["skeletonise"]["wall_s"] for r in km]), median([r["skeletonise"]["cpu_s"] for r in km])
    tot_wall, tot_cpu = median([r["total"]["wall_s"] for r in km]), median([r["total"]["cpu_s"] for r in km])
    stages = {k: median([r["stage_ms"][k] for r in lm]) for k in lm[0]["stage_ms"]}
    ratio = lm_wall / sk_wall
    return {
        "study": dict(STUDY, note="the paper's 151 slices of 286 × 286 pixels; its spacing is not given, "
                                  "the phantom's default 0.6 × 0.6 × 1.0 mm"),
        "core": args.core,
        "runs": args.runs,
        "kimimaro": {"version": KIMIMARO_VERSION, "teasar_params": km[0]["teasar_params"],
                     "anisotropy": km[0]["anisotropy"], "dust_threshold": km[0]["dust_threshold"],
                     "parallel": 1, "fix_branching": True, "threshold": km[0]["threshold"],
                     "lumen_voxels": km[0]["lumen_voxels"], "skeletons": km[0]["skeletons"]},
        "median": {
            "lumenmesh_wall_s": lm_wall, "lumenmesh_cpu_s": lm_cpu,
            "kimimaro_skeletonise_wall_s": sk_wall, "kimimaro_skeletonise_cpu_s": sk_cpu,
            "kimimaro_total_wall_s": tot_wall, "kimimaro_total_cpu_s": tot_cpu,
            "kimimaro_process_wall_s": median([r["process"]["wall_s"] for r in km]),
            "kimimaro_import_wall_s": median([r["import"]["wall_s"] for r in km]),
        },
        "ratio": {
            "wall_vs_skeletonise": ratio, "wall_vs_total": lm_wall / tot_wall,
            "cpu_vs_skeletonise": lm_cpu / sk_cpu, "cpu_vs_total": lm_cpu / tot_cpu,
            "per_run_wall_vs_skeletonise": [a["wall_s"] / b["skeletonise"]["wall_s"] for a, b in zip(lm, km)],
        },
        "goal_ratio": GOAL_RATIO,
        "meets_goal": ratio <= GOAL_RATIO,
        "lumenmesh_stage_ms_median": stages,
        "lumenmesh_stage_share_of_wall": {k: v / 1e3 / lm_wall for k, v in stages.items()},
        "lumenmesh_rings": lm[0]["rings"],
        "lumenmesh_centerline_length_mm": lm[0]["centerline_length_mm"],
        "lumenmesh_tracking": lm[0]["tracking"],
    }


def table(lm, km, s):
    st, k = s["study"], s["kimimaro"]
    tp = k["teasar_params"]
    rows = [f"study: {st['preset']} {st['width']} × {st['height']} × {st['slices']} {st['dtype']}, spacing "
            f"{st['spacing']} mm, threshold {k['threshold']} ({k['lumen_voxels']} lumen voxels); core {s['core']}",
            f"kimimaro {k['version']}: scale {tp['scale']}, const {tp['const']} mm, pdrf_scale {tp['pdrf_scale']}, "
            f"pdrf_exponent {tp['pdrf_exponent']}, anisotropy {tuple(k['anisotropy'])}, dust {k['dust_threshold']} "
            f"voxels, fix_branching, parallel 1; skeleton pieces (mm): "
            + ", ".join(f"{c['cable_length_mm']:.1f} ({c['branches']} branch points)" for c in k["skeletons"]),
            f"lumenmesh: {s['lumenmesh_rings']} rings, centreline {s['lumenmesh_centerline_length_mm']:.1f} mm",
            "",
            "run  lumenmesh wall  cpu     kimimaro skel wall  cpu     total wall  cpu     ratio wall/skel"]
    for i, (a, b) in enumerate(zip(lm, km)):
        rows.append(f"{i + 1:<4} {a['wall_s']:>12.3f} s {a['cpu_s']:>5.3f} s {b['skeletonise']['wall_s']:>16.3f} s "
                    f"{b['skeletonise']['cpu_s']:>5.3f} s {b['total']['wall_s']:>8.3f} s {b['total']['cpu_s']:>5.3f} s "
                    f"{a['wall_s'] / b['skeletonise']['wall_s']:>10.2f}")
    m, r = s["median"], s["ratio"]
    rows.append(f"med  {m['lumenmesh_wall_s']:>12.3f} s {m['lumenmesh_cpu_s']:>5.3f} s "
                f"{m['kimimaro_skeletonise_wall_s']:>16.3f} s {m['kimimaro_skeletonise_cpu_s']:>5.3f} s "
                f"{m['kimimaro_total_wall_s']:>8.3f} s {m['kimimaro_total_cpu_s']:>5.3f} s {r['wall_vs_skeletonise']:>10.2f}")
    rows.append(f"(kimimaro's process, with Python's start-up and imports: {m['kimimaro_process_wall_s']:.3f} s)")
    rows.append("")
    rows.append(f"lumenmesh / kimimaro: wall {r['wall_vs_skeletonise']:.2f} × the skeletonisation, "
                f"{r['wall_vs_total']:.2f} × load + threshold + skeletonisation; "
                f"CPU {r['cpu_vs_skeletonise']:.2f} × / {r['cpu_vs_total']:.2f} × "
                f"(goal ≤ {GOAL_RATIO}: {'met' if s['meets_goal'] else 'not met'})")
    rows.append("lumenmesh stage totals (median ms, share of the run's wall): " + ", ".join(
        f"{k.removesuffix('_ms')} {v:.0f} ({s['lumenmesh_stage_share_of_wall'][k]:.0%})"
        for k, v in s["lumenmesh_stage_ms_median"].items()))
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "hil" / "out" / "vs_kimimaro")
    ap.add_argument("--check", action="store_true", help=f"exit 1 when the ratio passes {GOAL_RATIO}")
    args = ap.parse_args()
    if not shutil.which("taskset"):
        sys.exit("vs_kimimaro: taskset not found (util-linux)")
    py = venv_python(ROOT / "hil" / "out")
    if not os.environ.get("LUMENMESH"):
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    bin_ = binary()
    out = args.out.resolve()
    series = out / "series"
    shutil.rmtree(series, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run([str(bin_), "phantom", STUDY["preset"], "--out", str(series), "--width", str(STUDY["width"]),
                    "--height", str(STUDY["height"]), "--slices", str(STUDY["slices"]),
                    "--spacing", STUDY["spacing"], "--dtype", STUDY["dtype"]], check=True, stderr=subprocess.DEVNULL)
    lm, km = [], []
    for i in range(args.runs):
        lm.append(lumenmesh_run(bin_, args.core, series, out / "mesh"))
        km.append(kimimaro_run(py, args.core, series))
        print(f"vs_kimimaro: run {i + 1}/{args.runs}: lumenmesh {lm[-1]['wall_s']:.3f} s, "
              f"kimimaro skeletonise {km[-1]['skeletonise']['wall_s']:.3f} s", file=sys.stderr)
    s = summarise(lm, km, args)
    (out / "vs_kimimaro.json").write_text(json.dumps({"summary": s, "lumenmesh_runs": lm, "kimimaro_runs": km},
                                                     indent=1))
    print(table(lm, km, s))
    print(f"wrote {out / 'vs_kimimaro.json'}")
    if args.check and not s["meets_goal"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
