#!/usr/bin/env python3
"""The reference side of hil/vs_kimimaro.py: loads a raw series folder
(CONTRACTS §1) the way lumenmesh reads it, thresholds it with the series'
own lumen threshold or window (series.toml), and skeletonises the mask with
kimimaro's TEASAR on the calling process only (parallel = 1). Prints one
JSON object on stdout: the timings (load, threshold, skeletonise, total;
wall and CPU seconds of this process), the mask's size and the skeletons
found (vertices, cable length in mm).

    python kimimaro_run.py SERIES [--const-mm C] [--scale S] [--dust VOXELS]

Needs numpy and kimimaro (hil/vs_kimimaro.py installs them in a venv).
"""
import argparse
import json
import sys
import time
import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy as np

T_START = (time.perf_counter(), time.process_time())
import kimimaro  # noqa: E402  (its import time is reported apart)

T_IMPORTED = (time.perf_counter(), time.process_time())

DTYPES = {"u8": "<u1", "u16": "<u2", "i16": "<i2"}


def load(series):
    """The slices as one (slice, row, column) array, each slice file read
    through a numpy memmap."""
    meta = tomllib.loads((series / "series.toml").read_text())
    w, h, dtype = meta["width"], meta["height"], np.dtype(DTYPES[meta["dtype"]])
    files = sorted(series.glob("slice_*.raw"))
    if meta.get("slices") is not None and len(files) != meta["slices"]:
        sys.exit(f"kimimaro_run: {len(files)} slice files, series.toml promises {meta['slices']}")
    vol = np.empty((len(files), h, w), dtype=dtype)
    for k, f in enumerate(files):
        vol[k] = np.memmap(f, dtype=dtype, mode="r", shape=(h, w))
    return meta, vol


def lumen(meta, vol):
    """The binary lumen mask of CONTRACTS §1: value ≥ threshold, LO ≤ value
    ≤ HI for a window, any non-zero value without a threshold (a mask)."""
    t = meta.get("threshold")
    if t is None:
        return vol != 0
    if isinstance(t, list):
        lo, hi = t
        return (vol >= lo) & (vol <= hi)
    return vol >= t


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("series", type=Path)
    ap.add_argument("--scale", type=float, default=1.5, help="TEASAR rolling-ball scale (× the distance to the wall)")
    ap.add_argument("--const-mm", type=float, default=3.0, help="TEASAR rolling-ball constant, mm")
    ap.add_argument("--dust", type=int, default=1000, help="components smaller than this many voxels are skipped")
    args = ap.parse_args()

    t0 = (time.perf_counter(), time.process_time())
    meta, vol = load(args.series)
    t1 = (time.perf_counter(), time.process_time())
    mask = lumen(meta, vol)
    # kimimaro indexes (x, y, z): the transpose of the (slice, row, column)
    # array is that, Fortran-ordered, without a copy.
    labels = np.asfortranarray(mask.T.astype(np.uint8))
    sx, sy, sz = meta["spacing"]
    t2 = (time.perf_counter(), time.process_time())
    params = {
        "scale": args.scale,
        "const": args.const_mm,
        "pdrf_scale": 100000,
        "pdrf_exponent": 4,
        # no soma in a tube: detection above any distance to the wall here
        "soma_detection_threshold": 1e6,
        "soma_acceptance_threshold": 1e6,
        "soma_invalidation_scale": 1.0,
        "soma_invalidation_const": 0.0,
        "max_paths": None,
    }
    skels = kimimaro.skeletonize(labels, teasar_params=params, anisotropy=(sx, sy, sz),
                                 dust_threshold=args.dust, fix_branching=True, fix_borders=True,
                                 progress=False, parallel=1)
    t3 = (time.perf_counter(), time.process_time())

    def span(a, b):
        return {"wall_s": b[0] - a[0], "cpu_s": b[1] - a[1]}

    out = {
        "series": str(args.series),
        "shape_xyz": [int(d) for d in labels.shape],
        "spacing_mm": [sx, sy, sz],
        "threshold": meta.get("threshold"),
        "lumen_voxels": int(mask.sum()),
        "teasar_params": params,
        "anisotropy": [sx, sy, sz],
        "dust_threshold": args.dust,
        "parallel": 1,
        "fix_branching": True,
        "kimimaro_version": version("kimimaro"),
        "import": span(T_START, T_IMPORTED),
        "load": span(t0, t1),
        "threshold_step": span(t1, t2),
        "skeletonise": span(t2, t3),
        "total": span(t0, t3),
        # every connected piece of every label's skeleton (the lumen, the
        # phantom's disconnected bright structure, ...), longest first
        "skeletons": sorted(({"label": int(k), "vertices": int(len(c.vertices)),
                              "terminals": int(len(c.terminals())), "branches": int(len(c.branches())),
                              "cable_length_mm": float(c.cable_length())}
                             for k, s in skels.items() for c in s.components()),
                            key=lambda c: -c["cable_length_mm"]),
    }
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
