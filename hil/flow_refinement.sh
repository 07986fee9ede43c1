#!/usr/bin/env bash
# The mesh-refinement study that chooses the default flow mesh: the same
# urethra flow on three O-grids, each twice as fine across as the last
# (nodes per ring 16, 32, 64; radial layers 4, 8, 16, i.e. 12, 24 and 48
# cells across; the wall growth per
# layer the square root of the coarser level's, so that the layers' spread
# is the same), then Δp of each against the finest, the observed order of
# convergence and Roache's grid convergence index (GCI, safety factor
# 1.25) of the two finer levels. The axial spacing is the ring log's (the
# snake's spacing_mm) on every level.
#
#   hil/flow_refinement.sh [OUT_DIR]
#
# OUT_DIR: a finished mesh output folder; without it the urethra phantom
# is written and meshed in a temporary folder. Each level runs in its own
# copy (OUT_DIR/refinement/L{n}); OUT_DIR's own outputs are not touched.
# Environment: FLOW_ML_S (default 2), FLOW_MODEL (default auto).
# Needs: python3 and the lumenmesh binary ($LUMENMESH, else
# target/release/lumenmesh). Takes about 10–20 minutes on two cores.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
bin=${LUMENMESH:-${CARGO_TARGET_DIR:-$here/target}/release/lumenmesh}
q=${FLOW_ML_S:-2}
model=${FLOW_MODEL:-auto}
[ -x "$bin" ] || {
  echo "flow_refinement: no lumenmesh binary at $bin (cargo build --release, or set LUMENMESH)" >&2
  exit 2
}
command -v python3 >/dev/null || {
  echo "flow_refinement: python3 not found" >&2
  exit 2
}

if [ $# -ge 1 ]; then
  out=$(realpath "$1")
else
  out=$(mktemp -d)/urethra
  echo "flow_refinement: urethra phantom and its mesh in $out" >&2
  "$bin" phantom urethra --out "$out.series" >/dev/null
  "$bin" mesh "$out.series" --out "$out" >/dev/null
fi
[ -f "$out/rings.jsonl" ] || {
  echo "flow_refinement: $out has no rings.jsonl (not a finished mesh folder)" >&2
  exit 2
}

levels=("16 4 1.3225" "32 8 1.15" "64 16 1.0724")
results=()
for n in 0 1 2; do
  read -r nodes layers growth <<<"${levels[$n]}"
  dir="$out/refinement/L$n"
  mkdir -p "$dir"
  cp "$out/rings.jsonl" "$dir/"
  [ -f "$out/report.json" ] && cp "$out/report.json" "$dir/"
  cat >"$dir/flow.toml" <<EOF
[flow]
nodes_per_ring = $nodes
[hex]
radial_layers = $layers
wall_growth = $growth
EOF
  echo "flow_refinement: level $n: $nodes nodes per ring, $layers layers (growth $growth)" >&2
  "$bin" flow "$dir" --flow-ml-s "$q" --model "$model" --config "$dir/flow.toml" \
    >"$dir/flow.log" 2>&1 || {
    tail -5 "$dir/flow.log" >&2
    exit 1
  }
  results+=("$dir/flow/summary.json")
done

python3 - "$q" "${results[@]}" <<'PY'
import json, math, sys
q = sys.argv[1]
runs = [json.load(open(p))["runs"][0] for p in sys.argv[2:]]
# cells across the O-grid: nodes / 4 + 2 × layers
across = [12, 24, 48]
print(f"flow rate {q} ml/s, model {runs[0]['model']}")
print(f"{'level':>5} {'across':>6} {'cells':>8} {'iters':>6} {'conv':>5} {'dp_pa':>10} {'dp_patches':>10} {'vs_fine_%':>9} {'wall_s':>7}")
fine = runs[2]["dp_pa"]
for i, r in enumerate(runs):
    print(f"{i:>5} {across[i]:>6} {r['cells']:>8} {r['iterations']:>6} {str(r['converged']):>5} "
          f"{r['dp_pa']:>10.4f} {r['dp_patches_pa']:>10.4f} {100 * (r['dp_pa'] - fine) / fine:>+9.3f} {r['wall_s']:>7.1f}")
f3, f2, f1 = (r["dp_pa"] for r in runs)
if (f3 - f2) * (f2 - f1) > 0:
    order = math.log(abs((f3 - f2) / (f2 - f1))) / math.log(2)
    gci = 1.25 * abs((f2 - f1) / f1) / (2 ** order - 1)
    extrap = f1 + (f1 - f2) / (2 ** order - 1)
    print(f"observed order {order:.2f}; GCI (fine) {100 * gci:.3f} %; Richardson extrapolation {extrap:.4f} Pa")
else:
    print("oscillatory convergence (the differences change sign): no observed order; "
          f"spread of the three levels {100 * (max(f1, f2, f3) - min(f1, f2, f3)) / abs(f1):.3f} %")
PY
