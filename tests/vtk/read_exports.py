#!/usr/bin/env python3
"""Reads the files of a lumenmesh output folder with VTK's own readers and
checks them against report.json and rings.jsonl.

    python3 tests/vtk/read_exports.py OUT [--require vts,vtp,ply,obj,csv,plot,vtu]

Every file present is checked: mesh.vtk, centerline.vtk (legacy VTK),
mesh.stl, surface.vts, surface.vtp, surface.ply, surface.obj, mesh.vtu,
rings.csv, area_profile.svg. `--require` names formats (as `--export` does)
whose files must be there. Prints one line for each check; exits 1 if any
check fails or a required file is missing, 2 if the folder cannot be read.

The surface checks (CONTRACTS §3: M rings x N nodes, ring r node i is
point r*N+i, quad (r,i)(r,i+1)(r+1,i+1)(r+1,i), normals outward):
  * point and cell counts (M*N points, (M-1)*N quads; vts: (N+1) x M x 1);
  * points equal the ring log's nodes, in order; cells equal the quads;
  * oriented: no directed edge is used twice (the faces agree on their
    orientation and no edge has more than two faces);
  * closed around: the only boundary edges are the 2N of the two end
    rings, in two loops of N (no seam left open);
  * outward: capped at both ends with fans to each end loop's centroid,
    the surface is closed (vtkFeatureEdges: no boundary, no non-manifold
    edge) and its signed volume is positive -- with consistent orientation,
    positive volume means every face's normal points out. vtkMassProperties
    gives the same volume, and the volume is close to the integral of the
    rings' areas over arc length.
"""

import argparse
import csv
import json
import math
import os
import sys
import time
import xml.etree.ElementTree as ET

import numpy as np
import vtk
from vtk.util.misc import calldata_type
from vtk.util.numpy_support import vtk_to_numpy

# format name of --export -> file name in the output folder
FILES = {
    "vts": "surface.vts",
    "vtp": "surface.vtp",
    "ply": "surface.ply",
    "obj": "surface.obj",
    "csv": "rings.csv",
    "plot": "area_profile.svg",
    "vtu": "mesh.vtu",
}
POINT_DATA = ["area_mm2", "equivalent_diameter_mm", "arc_length_mm"]
CSV_COLUMNS = [
    "index", "arc_length_mm", "center_x_mm", "center_y_mm", "center_z_mm",
    "area_mm2", "perimeter_mm", "equivalent_diameter_mm", "min_diameter_mm",
    "max_diameter_mm", "curvature_per_mm", "cut_by_border",
]
# |enclosed volume / integral of area ds - 1| allowed
VOLUME_TOLERANCE = 0.03


class Checks:
    def __init__(self):
        self.failed = []
        self.passed = 0

    def __call__(self, label, ok, detail=""):
        ok = bool(ok)
        print(f"  {'PASS' if ok else 'FAIL'}  {label}" + (f": {detail}" if detail else ""))
        if ok:
            self.passed += 1
        else:
            self.failed.append(label)
        return ok


class Study:
    """What report.json and rings.jsonl say of the run."""

    def __init__(self, out):
        with open(os.path.join(out, "report.json")) as f:
            self.report = json.load(f)
        self.n = int(self.report["nodes_per_ring"])
        self.rings = self.report["rings"]
        self.m = len(self.rings)
        nodes = []
        with open(os.path.join(out, "rings.jsonl")) as f:
            for line in f:
                if not line.endswith("\n"):
                    break  # torn last line
                nodes.append(json.loads(line)["nodes"])
        self.log_rings = len(nodes)
        self.nodes = np.array(nodes, dtype=float).reshape(-1, 3)
        self.centers = np.array([r["center"] for r in self.rings], dtype=float)
        self.value = {k: np.array([r[k] for r in self.rings], dtype=float) for k in POINT_DATA}

    def quads(self):
        m, n = self.m, self.n
        return [
            (r * n + i, r * n + (i + 1) % n, (r + 1) * n + (i + 1) % n, (r + 1) * n + i)
            for r in range(m - 1)
            for i in range(n)
        ]

    def area_integral_mm3(self):
        s, a = self.value["arc_length_mm"], self.value["area_mm2"]
        return float(np.sum(0.5 * (a[1:] + a[:-1]) * np.diff(s)))


def read(reader_class, path, ck):
    """Runs a VTK reader, failing on any error it reports."""
    reader = reader_class()
    if hasattr(reader, "ReadAllScalarsOn"):
        reader.ReadAllScalarsOn()  # legacy files: every SCALARS block, not the first only
    errors = []

    @calldata_type(vtk.VTK_STRING)
    def on_error(obj, event, message):
        errors.append(" ".join(str(message).split())[-300:])

    reader.AddObserver("ErrorEvent", on_error)
    reader.SetFileName(path)
    reader.Update()
    out = reader.GetOutput()
    ok = not errors and out is not None and out.GetNumberOfPoints() > 0
    ck(f"{reader_class.__name__} reads it", ok, "; ".join(errors) or ("" if ok else "no points read"))
    return out if ok else None


def points_of(data):
    return vtk_to_numpy(data.GetPoints().GetData()).astype(float)


def polys_of(poly):
    cells = []
    ids = vtk.vtkIdList()
    polys = poly.GetPolys()
    polys.InitTraversal()
    while polys.GetNextCell(ids):
        cells.append(tuple(ids.GetId(k) for k in range(ids.GetNumberOfIds())))
    return cells


def check_points(ck, pts, st, tol):
    if pts.shape != st.nodes.shape:
        ck("points = ring-log nodes, in order", False, f"{pts.shape} vs {st.nodes.shape}")
        return
    d = float(np.max(np.abs(pts - st.nodes))) if len(pts) else 0.0
    ck("points = ring-log nodes, in order", d <= tol, f"max |diff| {d:.3g} mm (tolerance {tol:g})")


def check_point_data(ck, data, st, per_ring):
    pd = data.GetPointData()
    for name in POINT_DATA:
        arr = pd.GetArray(name)
        if not ck(f"point data {name} present", arr is not None):
            continue
        v = vtk_to_numpy(arr).astype(float)
        want = np.repeat(st.value[name], per_ring)
        ok = v.shape == want.shape and np.allclose(v, want, rtol=1e-12, atol=1e-12)
        ck(f"point data {name} = each ring's value", ok, f"{v.size} values")


def closed_surface(ck, pts, cells, st, label_volume=True):
    """The orientation, closure and volume checks on any polygon surface."""
    n = st.n
    directed = {}
    for c in cells:
        for k in range(len(c)):
            e = (c[k], c[(k + 1) % len(c)])
            directed[e] = directed.get(e, 0) + 1
    twice = sum(1 for v in directed.values() if v > 1)
    ck("oriented: no directed edge used twice", twice == 0, f"{twice} edges used twice")
    boundary = [e for e in directed if (e[1], e[0]) not in directed]
    # the boundary's loops, by union-find over their vertices
    parent = {}

    def find(a):
        while parent.setdefault(a, a) != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in boundary:
        parent[find(a)] = find(b)
    loops = {}
    for a, b in boundary:
        loops.setdefault(find(a), []).append((a, b))
    sizes = sorted(len(v) for v in loops.values())
    ck(
        "closed around: boundary = the two end rings",
        len(boundary) == 2 * n and sizes == [n, n],
        f"{len(boundary)} boundary edges in loops of {sizes} (want 2 x {n})",
    )
    # cap each loop by a fan to its centroid, reversing its edges
    cap_pts = list(pts)
    tris = []
    for c in cells:
        tris += [(c[0], c[k], c[k + 1]) for k in range(1, len(c) - 1)]
    for edges in loops.values():
        verts = sorted({a for a, _ in edges})
        cap_pts.append(np.mean(pts[verts], axis=0))
        c = len(cap_pts) - 1
        tris += [(c, b, a) for a, b in edges]
    p = np.array(cap_pts)
    t = np.array(tris)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    signed = float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)
    ck("outward: capped signed volume > 0", signed > 0, f"{signed:.6g} mm3")
    # the capped surface through VTK's own filters
    poly = vtk.vtkPolyData()
    vp = vtk.vtkPoints()
    for q in p:
        vp.InsertNextPoint(*q)
    poly.SetPoints(vp)
    ca = vtk.vtkCellArray()
    for tri in tris:
        ca.InsertNextCell(3, [int(x) for x in tri])
    poly.SetPolys(ca)
    fe = vtk.vtkFeatureEdges()
    fe.SetInputData(poly)
    fe.BoundaryEdgesOn()
    fe.NonManifoldEdgesOn()
    fe.FeatureEdgesOff()
    fe.ManifoldEdgesOff()
    fe.Update()
    open_edges = fe.GetOutput().GetNumberOfCells()
    ck("capped surface closed (vtkFeatureEdges)", open_edges == 0,
       f"{open_edges} boundary or non-manifold edges")
    mp = vtk.vtkMassProperties()
    mp.SetInputData(poly)
    mp.Update()
    vol = mp.GetVolume()
    ck("vtkMassProperties volume = signed volume", abs(vol - abs(signed)) <= 1e-6 * abs(vol),
       f"{vol:.6g} mm3")
    if label_volume and st.m > 1:
        integral = st.area_integral_mm3()
        ratio = signed / integral if integral > 0 else float("nan")
        ck("volume ~ integral of ring areas over arc length",
           abs(ratio - 1) <= VOLUME_TOLERANCE, f"ratio {ratio:.4f} (tolerance {VOLUME_TOLERANCE})")
    return signed


def check_quad_surface(ck, pts, cells, st, tol, ordered=True):
    m, n = st.m, st.n
    ck("points = rings x N", len(pts) == m * n, f"{len(pts)} (want {m} x {n})")
    ck("cells = (rings - 1) x N quads", len(cells) == (m - 1) * n and all(len(c) == 4 for c in cells),
       f"{len(cells)} cells (want {(m - 1) * n}), sizes {sorted({len(c) for c in cells})}")
    if ordered:
        check_points(ck, pts, st, tol)
        ck("cells = CONTRACTS §3 quads, in order", cells == st.quads())
    return closed_surface(ck, pts, cells, st)


def check_legacy_mesh(ck, path, st):
    poly = read(vtk.vtkPolyDataReader, path, ck)
    if poly is None:
        return
    gen = read(vtk.vtkGenericDataObjectReader, path, ck)
    ck("vtkGenericDataObjectReader: POLYDATA", gen is not None and gen.IsA("vtkPolyData"))
    # legacy VTK is written with 9 decimals
    return check_quad_surface(ck, points_of(poly), polys_of(poly), st, 1e-8)


def check_centerline(ck, path, st):
    poly = read(vtk.vtkPolyDataReader, path, ck)
    if poly is None:
        return
    ck("points = rings", poly.GetNumberOfPoints() == st.m, f"{poly.GetNumberOfPoints()}")
    line = poly.GetCell(0)
    ck("one polyline through every ring centre, in order",
       poly.GetNumberOfLines() == 1 and [line.GetPointId(k) for k in range(line.GetNumberOfPoints())]
       == list(range(st.m)))
    d = float(np.max(np.abs(points_of(poly) - st.centers)))
    ck("points = ring centres", d <= 1e-8, f"max |diff| {d:.3g} mm")
    for name in ["area_mm2", "equivalent_diameter_mm"]:
        arr = poly.GetPointData().GetArray(name)
        # legacy VTK is written with 9 decimals
        ok = arr is not None and np.allclose(vtk_to_numpy(arr), st.value[name], rtol=0, atol=1e-8)
        ck(f"point data {name} = report", ok)


def check_stl(ck, path, st):
    poly = read(vtk.vtkSTLReader, path, ck)  # merges coincident points
    if poly is None:
        return
    cells = polys_of(poly)
    m, n = st.m, st.n
    ck("triangles = 2 x (rings - 1) x N", len(cells) == 2 * (m - 1) * n and all(len(c) == 3 for c in cells),
       f"{len(cells)}")
    ck("merged points = rings x N", poly.GetNumberOfPoints() == m * n, f"{poly.GetNumberOfPoints()}")
    return closed_surface(ck, points_of(poly), cells, st)


def check_vts(ck, path, st):
    grid = read(vtk.vtkXMLStructuredGridReader, path, ck)
    if grid is None:
        return
    m, n = st.m, st.n
    e = grid.GetExtent()
    dims = (e[1] - e[0] + 1, e[3] - e[2] + 1, e[5] - e[4] + 1)
    ck("dimensions (N+1) x rings x 1", tuple(dims) == (n + 1, m, 1), f"{tuple(dims)}")
    ck("points = (N+1) x rings", grid.GetNumberOfPoints() == (n + 1) * m, f"{grid.GetNumberOfPoints()}")
    ck("cells = N x (rings - 1)", grid.GetNumberOfCells() == n * (m - 1), f"{grid.GetNumberOfCells()}")
    if tuple(dims) != (n + 1, m, 1):
        return
    pts = points_of(grid).reshape(m, n + 1, 3)
    seam = float(np.max(np.abs(pts[:, n] - pts[:, 0])))
    ck("closing column i = N repeats i = 0", seam == 0.0, f"max |diff| {seam:.3g} mm")
    check_point_data(ck, grid, st, n + 1)
    # VTK's own cells of the grid, numbered as CONTRACTS §3's vertices
    cells = []
    for c in range(grid.GetNumberOfCells()):
        cell = grid.GetCell(c)
        ids = [cell.GetPointId(k) for k in range(cell.GetNumberOfPoints())]
        cells.append(tuple((p // (n + 1)) * n + (p % (n + 1)) % n for p in ids))
    ck("cells are VTK_QUAD", all(grid.GetCellType(c) == vtk.VTK_QUAD for c in range(grid.GetNumberOfCells())))
    return check_quad_surface(ck, pts[:, :n].reshape(-1, 3), cells, st, 1e-12)


def check_vtp(ck, path, st):
    poly = read(vtk.vtkXMLPolyDataReader, path, ck)
    if poly is None:
        return
    pts = points_of(poly)
    cells = polys_of(poly)
    volume = check_quad_surface(ck, pts, cells, st, 1e-12)
    check_point_data(ck, poly, st, st.n)
    normals = poly.GetCellData().GetArray("Normals")
    if normals is None:
        print("  ----  no cell normals (optional)")
        return volume
    nv = vtk_to_numpy(normals).astype(float)
    ok = nv.shape == (len(cells), 3) and all(len(c) == 4 for c in cells)
    if ok and cells:
        q = pts[np.array(cells)]
        # Newell's normal of a quad: the cross product of its diagonals
        geo = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
        geo /= np.maximum(np.linalg.norm(geo, axis=1), 1e-300)[:, None]
        worst = float(np.min(np.einsum("ij,ij->i", nv, geo)))
        unit = float(np.max(np.abs(np.linalg.norm(nv, axis=1) - 1)))
        ok = worst > 0.999 and unit < 1e-9
        detail = f"min cos to the quads' geometric normals {worst:.6f}, max | |n| - 1 | {unit:.2g}"
    else:
        detail = f"shape {nv.shape} for {len(cells)} cells"
    ck("cell Normals = the quads' right-handed unit normals", ok, detail)
    return volume


def float32_tolerance(st):
    return 1e-6 * (1.0 + float(np.max(np.abs(st.nodes))))


def check_ply(ck, path, st):
    poly = read(vtk.vtkPLYReader, path, ck)
    if poly is None:
        return
    # vtkPLYReader keeps points as float32
    return check_quad_surface(ck, points_of(poly), polys_of(poly), st, float32_tolerance(st))


def check_obj(ck, path, st):
    poly = read(vtk.vtkOBJReader, path, ck)
    if poly is None:
        return
    return check_quad_surface(ck, points_of(poly), polys_of(poly), st, float32_tolerance(st))


# VTK hexahedron corners: each corner's three neighbours, right-handed
HEX_CORNERS = [(0, 1, 3, 4), (1, 2, 0, 5), (2, 3, 1, 6), (3, 0, 2, 7),
               (4, 7, 5, 0), (5, 4, 6, 1), (6, 5, 7, 2), (7, 6, 4, 3)]


def tube_volume(rings):
    """Enclosed volume of a quad tube (rings × n nodes, in order), its ends
    capped by fans to each end ring's centroid (mm³, by signed tetrahedra)."""
    m, n = rings.shape[0], rings.shape[1]
    tris = []
    for r in range(m - 1):
        for i in range(n):
            a, b = rings[r, i], rings[r, (i + 1) % n]
            c, d = rings[r + 1, (i + 1) % n], rings[r + 1, i]
            tris += [(a, b, c), (a, c, d)]
    for r, flip in ((0, True), (m - 1, False)):
        c = rings[r].mean(axis=0)
        for i in range(n):
            a, b = rings[r, i], rings[r, (i + 1) % n]
            tris.append((c, b, a) if flip else (c, a, b))
    t = np.array(tris)
    return abs(float(np.sum(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])))) / 6.0)


def check_vtu(ck, path, st, surface_volume):
    """The hex mesh: it runs between the first and last rings not cut by
    the image's border (README: Exports)."""
    grid = read(vtk.vtkXMLUnstructuredGridReader, path, ck)
    if grid is None:
        return
    whole = [k for k, r in enumerate(st.rings) if not r.get("cut_by_border", False)]
    lo, hi = (whole[0], whole[-1]) if whole else (0, st.m - 1)
    n = st.n
    m = hi - lo + 1
    sub = st.nodes.reshape(st.m, n, 3)[lo : hi + 1]
    surface_volume = tube_volume(sub) if (lo, hi) != (0, st.m - 1) else surface_volume
    np_, nc = grid.GetNumberOfPoints(), grid.GetNumberOfCells()
    ck("points = rings x points per section", np_ % m == 0, f"{np_} points, {m} rings")
    ck("cells = (rings - 1) x cells per section", m > 1 and nc % (m - 1) == 0 and nc > 0,
       f"{nc} cells")
    types = np.array([grid.GetCellType(c) for c in range(nc)])
    ck("every cell is VTK_HEXAHEDRON", types.size == nc and np.all(types == vtk.VTK_HEXAHEDRON))
    pts = points_of(grid)
    if np_ % m == 0:
        per = np_ // m
        ring_pts = pts.reshape(m, per, 3)[:, :n].reshape(-1, 3)
        d = float(np.max(np.abs(ring_pts - sub.reshape(-1, 3))))
        ck("section r's first N points = ring r's nodes", d <= 1e-9, f"max |diff| {d:.3g} mm")
    conn = vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, 8)
    h = pts[conn]
    jac = np.stack([
        np.einsum("ij,ij->i", h[:, a] - h[:, k], np.cross(h[:, b] - h[:, k], h[:, c] - h[:, k]))
        for k, a, b, c in HEX_CORNERS
    ], axis=1)
    ck("every hexahedron right-handed (8 corner Jacobians > 0)", np.all(jac > 0),
       f"min corner Jacobian {float(jac.min()):.4g} mm3, {int(np.sum(np.any(jac <= 0, axis=1)))} bad cells")
    size = vtk.vtkCellSizeFilter()
    size.SetInputData(grid)
    size.ComputeVolumeOn()
    size.Update()
    vol = float(np.sum(vtk_to_numpy(size.GetOutput().GetCellData().GetArray("Volume"))))
    if surface_volume:
        ratio = vol / surface_volume
        ck("volume (vtkCellSizeFilter) = the surface's enclosed volume", abs(ratio - 1) < 0.01,
           f"{vol:.6g} mm3, ratio {ratio:.5f}")
    else:
        ck("volume (vtkCellSizeFilter) > 0", vol > 0, f"{vol:.6g} mm3")
    # conforming: its outer surface is closed
    surf = vtk.vtkDataSetSurfaceFilter()
    surf.SetInputData(grid)
    surf.Update()
    fe = vtk.vtkFeatureEdges()
    fe.SetInputData(surf.GetOutput())
    fe.BoundaryEdgesOn()
    fe.NonManifoldEdgesOn()
    fe.FeatureEdgesOff()
    fe.ManifoldEdgesOff()
    fe.Update()
    faces = surf.GetOutput().GetNumberOfCells()
    per_cap = (nc // (m - 1)) if m > 1 else 0
    open_edges = fe.GetOutput().GetNumberOfCells()
    ck("conforming: outer surface closed, = wall quads + 2 end sections",
       open_edges == 0 and faces == (m - 1) * n + 2 * per_cap,
       f"{open_edges} open edges; {faces} faces (want {(m - 1) * n} + 2 x {per_cap})")
    arrays = [grid.GetPointData().GetArrayName(k) for k in range(grid.GetPointData().GetNumberOfArrays())]
    arrays += [grid.GetCellData().GetArrayName(k) for k in range(grid.GetCellData().GetNumberOfArrays())]
    print(f"  ----  arrays: {', '.join(arrays) or 'none'}")


def check_csv(ck, path, st):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    ck("header", rows and rows[0] == CSV_COLUMNS, ",".join(rows[0]) if rows else "empty")
    body = rows[1:]
    ck("one row per ring", len(body) == st.m, f"{len(body)} rows, {st.m} rings")
    if not body or rows[0] != CSV_COLUMNS:
        return
    col = {c: k for k, c in enumerate(CSV_COLUMNS)}
    exact = True
    for row, r in zip(body, st.rings):
        want = {
            "index": float(r["index"]), "arc_length_mm": r["arc_length_mm"],
            "center_x_mm": r["center"][0], "center_y_mm": r["center"][1], "center_z_mm": r["center"][2],
            "area_mm2": r["area_mm2"], "perimeter_mm": r["perimeter_mm"],
            "equivalent_diameter_mm": r["equivalent_diameter_mm"],
            "min_diameter_mm": r["min_diameter_mm"], "max_diameter_mm": r["max_diameter_mm"],
            "cut_by_border": 1.0 if r.get("cut_by_border", False) else 0.0,
        }
        exact &= all(float(row[col[k]]) == v for k, v in want.items())
    ck("values = report.json's, exactly (full precision)", exact)
    k = [row[col["curvature_per_mm"]] for row in body]
    defined = [float(x) for x in k if x != ""]
    ck("curvature empty at both ends, >= 0 and finite elsewhere",
       k[0] == "" and k[-1] == "" and all(math.isfinite(x) and x >= 0 for x in defined),
       f"{len(defined)} defined, median {np.median(defined) if defined else float('nan'):.4g}, "
       f"max {max(defined) if defined else float('nan'):.4g} /mm")


def check_svg(ck, path, st):
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        ck("well-formed XML", False, str(e))
        return
    ck("well-formed SVG", root.tag.endswith("svg"))
    texts = [t.text or "" for t in root.iter() if t.tag.endswith("text")]
    ma = st.report.get("minimum_area")
    if ma:
        hit = [t for t in texts if f"(ring {ma['ring']})" in t and "minimum area" in t]
        ck("minimum-area ring labelled", bool(hit), hit[0] if hit else f"ring {ma['ring']} not found")
    ck("axis labels and title", any("arc length" in t for t in texts) and any("area (mm" in t for t in texts)
       and any("diameter" in t for t in texts) and any("profile" in t for t in texts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="a lumenmesh output folder")
    ap.add_argument("--require", default="", help="formats whose files must be there, e.g. vts,vtp,ply")
    a = ap.parse_args()
    try:
        st = Study(a.out)
    except (OSError, ValueError, KeyError) as e:
        print(f"read_exports: {a.out}: {e}", file=sys.stderr)
        return 2
    print(f"{a.out}: {st.m} rings x {st.n} nodes (VTK {vtk.vtkVersion.GetVTKVersion()})")
    ck = Checks()
    if not ck("at least 2 rings and 3 nodes per ring", st.m >= 2 and st.n >= 3):
        return 1
    ck("rings.jsonl holds the report's rings", st.log_rings == st.m, f"{st.log_rings} lines")
    for fmt in filter(None, (s.strip() for s in a.require.split(","))):
        name = FILES.get(fmt, fmt)
        ck(f"required {fmt}: {name} present", os.path.isfile(os.path.join(a.out, name)))
    volume = {}
    plan = [
        ("mesh.vtk", check_legacy_mesh), ("centerline.vtk", check_centerline), ("mesh.stl", check_stl),
        ("surface.vts", check_vts), ("surface.vtp", check_vtp), ("surface.ply", check_ply),
        ("surface.obj", check_obj),
        # the volume mesh against the enclosed volume of mesh.vtk
        ("mesh.vtu", lambda ck, path, st: check_vtu(ck, path, st, volume.get("mesh.vtk"))),
        ("rings.csv", check_csv), ("area_profile.svg", check_svg),
    ]
    for name, fn in plan:
        path = os.path.join(a.out, name)
        if not os.path.isfile(path):
            continue
        print(f"{name}:")
        t = time.perf_counter()
        volume[name] = fn(ck, path, st)
        print(f"  ({(time.perf_counter() - t) * 1e3:.0f} ms)")
    total = ck.passed + len(ck.failed)
    print(f"read_exports: {ck.passed} passed, {len(ck.failed)} failed")
    if ck.failed:
        print("failed: " + "; ".join(ck.failed), file=sys.stderr)
    return 1 if ck.failed or total == 0 else 0


if __name__ == "__main__":
    sys.exit(main())
