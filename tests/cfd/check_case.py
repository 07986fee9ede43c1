#!/usr/bin/env python3
"""Checks one phantom's hexahedral exports with OpenFOAM's own tools' output.

    check_case.py PRESET DIR

DIR holds series/truth.json, out/rings.jsonl, out/export.json (what the
exporter printed: cell count and times), out/checkMesh.log (checkMesh of
out/openfoam), p3d/plot3dToFoam.log and p3d/checkMesh.log (the Plot3D file
converted by plot3dToFoam and checked). Prints one table row; exits 1 when a
bound is broken, naming it on stderr. Standard library only.
"""

import json
import math
import re
import sys

MAX_NON_ORTHO_DEG = 60.0
MAX_SKEWNESS = 3.0
MAX_VOLUME_ERROR = 0.02

HEADER = (
    f"{'phantom':<9} {'rings':>5} {'cells':>7} {'nonorth°':>8} {'skew':>5} "
    f"{'V hex mm³':>9} {'V true':>8} {'V err':>6} {'p3d cells':>9} "
    f"{'build ms':>8} {'foam ms':>7} {'p3d ms':>6} {'vtu ms':>6}  result"
)


def checkmesh(path):
    """The figures of a checkMesh log, and its failed checks."""
    text = open(path, encoding="utf-8", errors="replace").read()
    out = {"failures": []}

    def grab(pattern, key, conv=float):
        m = re.search(pattern, text, re.M)
        out[key] = conv(m.group(1)) if m else None

    grab(r"^\s*cells:\s+(\d+)", "cells", int)
    grab(r"Mesh non-orthogonality Max:\s*([-\d.eE+]+)", "non_ortho_deg")
    grab(r"Max skewness\s*=\s*([-\d.eE+]+)", "skewness")
    grab(r"Min volume\s*=\s*([-\d.eE+]+?)\.?\s", "min_volume_m3")
    grab(r"Total volume\s*=\s*([-\d.eE+]+?)\.?\s", "total_volume_m3")
    for line in text.splitlines():
        if "***" in line:
            out["failures"].append(line.strip())
    if not re.search(r"^\s*Mesh OK\.", text, re.M):
        out["failures"].append("no 'Mesh OK.'")
    if "FOAM FATAL" in text:
        out["failures"].append("FOAM FATAL ERROR")
    return out


def truth_volume(truth_path, rings_path):
    """Analytic lumen volume between the first and last whole ring centres:
    the integral of pi·a·b along the true centerline, between the arc
    positions of the two centres projected onto it (mm³)."""
    t = json.load(open(truth_path))
    cl = t["centerline"]
    area = [math.pi * a * b for a, b in t["semi_axes"]]
    s = [0.0]
    for p, q in zip(cl, cl[1:]):
        s.append(s[-1] + math.dist(p, q))

    def arc_of(c):
        best = (math.inf, 0.0)
        for i in range(len(cl) - 1):
            a, b = cl[i], cl[i + 1]
            d = [b[k] - a[k] for k in range(3)]
            dd = sum(x * x for x in d) or 1e-300
            u = max(0.0, min(1.0, sum((c[k] - a[k]) * d[k] for k in range(3)) / dd))
            q = [a[k] + u * d[k] for k in range(3)]
            dist = math.dist(q, c)
            if dist < best[0]:
                best = (dist, s[i] + u * (s[i + 1] - s[i]))
        return best[1]

    rings = [json.loads(l) for l in open(rings_path) if l.endswith("\n")]
    # The hex mesh runs between the first and last rings not cut by the
    # image's border (README: Exports).
    whole = [r for r in rings if not r.get("cut_by_border", False)] or rings
    first, last = whole[0], whole[-1]
    s0, s1 = sorted((arc_of(first["center"]), arc_of(last["center"])))

    def area_at(x):
        for i in range(len(s) - 1):
            if s[i] <= x <= s[i + 1]:
                u = (x - s[i]) / ((s[i + 1] - s[i]) or 1e-300)
                return area[i] + u * (area[i + 1] - area[i])
        return area[0] if x < s[0] else area[-1]

    # trapezoid over the truth's own samples, with the partial ends
    xs = [s0] + [x for x in s if s0 < x < s1] + [s1]
    return sum(0.5 * (area_at(a) + area_at(b)) * (b - a) for a, b in zip(xs, xs[1:]))


def main():
    if len(sys.argv) == 2 and sys.argv[1] == "--header":
        print(HEADER)
        return 0
    preset, d = sys.argv[1], sys.argv[2]
    problems = []
    ex = json.load(open(f"{d}/out/export.json"))
    cm = checkmesh(f"{d}/out/checkMesh.log")
    problems += [f"checkMesh: {f}" for f in cm["failures"]]
    for key in ("cells", "non_ortho_deg", "skewness", "min_volume_m3", "total_volume_m3"):
        if cm[key] is None:
            problems.append(f"checkMesh: no {key} in its output")
    if cm["cells"] is not None and cm["cells"] != ex["cells"]:
        problems.append(f"checkMesh counts {cm['cells']} cells, the exporter {ex['cells']}")
    if cm["non_ortho_deg"] is not None and cm["non_ortho_deg"] > MAX_NON_ORTHO_DEG:
        problems.append(f"max non-orthogonality {cm['non_ortho_deg']}° > {MAX_NON_ORTHO_DEG}°")
    if cm["skewness"] is not None and cm["skewness"] > MAX_SKEWNESS:
        problems.append(f"max skewness {cm['skewness']} > {MAX_SKEWNESS}")
    if cm["min_volume_m3"] is not None and cm["min_volume_m3"] <= 0:
        problems.append(f"a cell volume ≤ 0 ({cm['min_volume_m3']} m³)")
    v_hex = (cm["total_volume_m3"] or 0.0) * 1e9
    v_true = truth_volume(f"{d}/series/truth.json", f"{d}/out/rings.jsonl")
    err = (v_hex - v_true) / v_true
    if abs(err) > MAX_VOLUME_ERROR:
        problems.append(f"volume {v_hex:.1f} mm³ vs analytic {v_true:.1f} mm³ ({100 * err:+.2f} %)")
    p3 = checkmesh(f"{d}/p3d/checkMesh.log")
    conv = open(f"{d}/p3d/plot3dToFoam.log", encoding="utf-8", errors="replace").read()
    if "FOAM FATAL" in conv or not re.search(r"^End", conv, re.M):
        problems.append("plot3dToFoam did not finish")
    if p3["cells"] != ex["cells"]:
        problems.append(f"plot3dToFoam made {p3['cells']} cells, the exporter {ex['cells']}")
    if p3["total_volume_m3"] and abs(p3["total_volume_m3"] * 1e9 - v_hex) > 1e-6 * v_hex:
        problems.append(f"plot3dToFoam's volume {p3['total_volume_m3'] * 1e9:.3f} mm³ ≠ {v_hex:.3f}")
    ms = ex.get("ms", {})
    fmt = lambda k: f"{ms[k]:.0f}" if k in ms else "-"
    print(
        f"{preset:<9} {ex.get('rings', 0):>5} {ex['cells']:>7} "
        f"{cm['non_ortho_deg'] or float('nan'):>8.2f} {cm['skewness'] or float('nan'):>5.2f} "
        f"{v_hex:>9.1f} {v_true:>8.1f} {100 * err:>+5.2f}% {p3['cells'] or 0:>9} "
        f"{fmt('build'):>8} {fmt('openfoam'):>7} {fmt('plot3d'):>6} {fmt('vtu'):>6}  "
        f"{'ok' if not problems else 'FAIL'}"
    )
    for p in problems:
        print(f"check_case: {preset}: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
