#!/usr/bin/env bash
# The hexahedral O-grid exports checked by the real tools: for each phantom
# preset, write the phantom, mesh it, write the openfoam / plot3d / vtu
# exports, then
#   - checkMesh -case OUT/openfoam: "Mesh OK.", no "***" check failure,
#     max non-orthogonality <= 60 deg, max skewness <= 3, no cell volume <= 0,
#     total volume within 2 % of the phantom's analytic lumen volume between
#     the first and last ring (checkMesh exits 0 even when checks fail, so
#     its text is read: tests/cfd/check_case.py);
#   - plot3dToFoam -noBlank on OUT/mesh.p3d in a scratch case: it must finish
#     and give the same cell count (and volume) as the exporter;
#   - OUT/mesh.vtu: well-formed XML, NumberOfCells hexahedra (type 12).
# Prints a table per phantom; exits non-zero on any failure.
#
# Needs OpenFOAM's checkMesh and plot3dToFoam (Debian: apt-get install -y
# openfoam) and python3. Env: PRESETS (default: all six), KEEP=1 keeps the
# work folder, CARGO_TARGET_DIR as for cargo.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
here="$root/tests/cfd"

if ! command -v checkMesh >/dev/null 2>&1 || ! command -v plot3dToFoam >/dev/null 2>&1; then
  echo "check_openfoam: checkMesh / plot3dToFoam not found (apt-get install -y openfoam)" >&2
  exit 1
fi
# Debian's OpenFOAM finds its etc/ (controlDict, cellModels) through this.
if [ -z "${WM_PROJECT_DIR:-}" ] && [ -f /usr/share/openfoam/etc/controlDict ]; then
  export WM_PROJECT_DIR=/usr/share/openfoam
fi

cargo build --release --quiet --bin lumenmesh --example hex_export
target="${CARGO_TARGET_DIR:-$root/target}"
bin="$target/release/lumenmesh"
example="$target/release/examples/hex_export"

work=$(mktemp -d)
if [ "${KEEP:-0}" = 1 ]; then
  echo "check_openfoam: work folder $work"
else
  trap 'rm -rf "$work"' EXIT
fi

presets=${PRESETS:-"straight oblique curved stenosis urethra elliptic"}
fail=0
table="$work/table.txt"
python3 "$here/check_case.py" --header > "$table"
for preset in $presets; do
  d="$work/$preset"
  mkdir -p "$d/p3d"
  if ! "$bin" phantom "$preset" --out "$d/series" > "$d/phantom.log" 2>&1; then
    echo "check_openfoam: $preset: phantom failed" >&2; cat "$d/phantom.log" >&2; fail=1; continue
  fi
  # The CLI's --export when it writes these formats, else the example.
  if "$bin" mesh "$d/series" --out "$d/out" --export openfoam,plot3d,vtu > "$d/mesh.log" 2>&1; then
    python3 - "$d/out" <<'EOF'
import json, sys
out = sys.argv[1]
rep = json.load(open(f"{out}/report.json"))
ms = {e["format"]: e["ms"] for e in rep.get("exports", [])}
json.dump({"rings": len(rep["rings"]), "cells": None, "ms": ms}, open(f"{out}/export.json", "w"))
EOF
  elif grep -q -e "not available in this build" -e "unexpected argument '--export'" "$d/mesh.log"; then
    rm -rf "$d/out"
    if ! "$bin" mesh "$d/series" --out "$d/out" > "$d/mesh.log" 2>&1; then
      echo "check_openfoam: $preset: mesh failed" >&2; cat "$d/mesh.log" >&2; fail=1; continue
    fi
    if ! "$example" "$d/out" > "$d/out/export.json" 2> "$d/export.log"; then
      echo "check_openfoam: $preset: hex export failed" >&2; cat "$d/export.log" >&2; fail=1; continue
    fi
  else
    echo "check_openfoam: $preset: mesh --export failed" >&2; cat "$d/mesh.log" >&2; fail=1; continue
  fi
  for f in openfoam/constant/polyMesh/boundary mesh.p3d mesh.vtu; do
    if [ ! -s "$d/out/$f" ]; then
      echo "check_openfoam: $preset: $f not written" >&2; fail=1; continue 2
    fi
  done
  checkMesh -case "$d/out/openfoam" > "$d/out/checkMesh.log" 2>&1 || true
  # plot3dToFoam into a scratch case (it reads system/controlDict), mm -> m.
  cp -r "$d/out/openfoam/system" "$d/p3d/system"
  plot3dToFoam -case "$d/p3d" -noBlank -scale 0.001 "$d/out/mesh.p3d" > "$d/p3d/plot3dToFoam.log" 2>&1 || true
  checkMesh -case "$d/p3d" > "$d/p3d/checkMesh.log" 2>&1 || true
  # With the CLI path the cell count is checkMesh's (the row compares the
  # Plot3D conversion against it).
  python3 - "$d" <<'EOF'
import json, re, sys
d = sys.argv[1]
ex = json.load(open(f"{d}/out/export.json"))
if ex.get("cells") is None:
    m = re.search(r"^\s*cells:\s+(\d+)", open(f"{d}/out/checkMesh.log").read(), re.M)
    ex["cells"] = int(m.group(1)) if m else -1
    json.dump(ex, open(f"{d}/out/export.json", "w"))
EOF
  # The VTU: well-formed, hexahedra only, counts as declared.
  if ! python3 - "$d/out/mesh.vtu" 2> "$d/vtu.log" <<'EOF'
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
piece = root.find("UnstructuredGrid/Piece")
n_pts, n_cells = int(piece.get("NumberOfPoints")), int(piece.get("NumberOfCells"))
arrays = {a.get("Name"): a.text.split() for a in piece.iter("DataArray")}
assert len(arrays["Points"]) == 3 * n_pts, "points"
assert len(arrays["connectivity"]) == 8 * n_cells, "connectivity"
assert all(t == "12" for t in arrays["types"]) and len(arrays["types"]) == n_cells, "types"
assert max(map(int, arrays["connectivity"])) < n_pts, "connectivity range"
assert len(arrays["block"]) == n_cells and len(arrays["wall_distance_mm"]) == n_pts, "data"
EOF
  then
    echo "check_openfoam: $preset: mesh.vtu is not a valid hexahedral UnstructuredGrid" >&2
    cat "$d/vtu.log" >&2; fail=1
  fi
  if ! python3 "$here/check_case.py" "$preset" "$d" >> "$table"; then
    fail=1
    grep -h -e '\*\*\*' -e 'FATAL' "$d/out/checkMesh.log" "$d/p3d/plot3dToFoam.log" >&2 || true
  fi
done
cat "$table"
if [ "$fail" != 0 ]; then
  echo "check_openfoam: FAILED" >&2
  exit 1
fi
echo "check_openfoam: all phantoms pass checkMesh and plot3dToFoam"
