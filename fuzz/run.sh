#!/usr/bin/env bash
# Bounded fuzzing of lumenmesh's intake (see fuzz/README.md).
#
#   fuzz/run.sh [SECONDS] [TARGET...]
#
# Runs each target (default: all of `cargo fuzz list`) for SECONDS (default
# $FUZZ_SECONDS, else 60), copies every crash, oom, timeout or leak input into
# tests/fuzz_cases/<target>/ (where tests/fuzz_regressions.rs replays it), and
# exits 1 if any target found one (2 if the fuzzers could not be built).
#
# Environment:
#   FUZZ_SECONDS    seconds per target when no argument gives them (60)
#   FUZZ_SANITIZER  cargo fuzz --sanitizer: none (default; the code under test
#                   is safe Rust) or address, ...
#   FUZZ_TOOLCHAIN  rustup toolchain to use; default: nightly if installed,
#                   else the default toolchain; any but nightly runs with
#                   RUSTC_BOOTSTRAP=1 (so FUZZ_TOOLCHAIN=stable is CI's case)
#   FUZZ_ARGS       extra libFuzzer arguments
set -uo pipefail

fuzz_dir=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$fuzz_dir")
cases_dir="$root/tests/fuzz_cases"
log_dir="$fuzz_dir/target/run-logs"

secs=${FUZZ_SECONDS:-60}
if [ $# -gt 0 ]; then
  secs=$1
  shift
fi
case "$secs" in
  '' | *[!0-9]*)
    echo "run.sh: SECONDS must be a whole number (got '$secs')" >&2
    exit 2
    ;;
esac
sanitizer=${FUZZ_SANITIZER:-none}

if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "run.sh: installing cargo-fuzz" >&2
  cargo install --locked cargo-fuzz || exit 2
fi

# cargo fuzz needs nightly compiler flags: nightly if there is one, else the
# stable compiler told to accept them.
toolchain=${FUZZ_TOOLCHAIN:-}
if [ -z "$toolchain" ] && command -v rustup >/dev/null 2>&1 &&
  rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  toolchain=nightly
fi
case "$toolchain" in
  nightly*) ;;
  *) export RUSTC_BOOTSTRAP=1 ;;
esac
cargo_fuzz() {
  if [ -n "$toolchain" ]; then
    cargo "+$toolchain" fuzz "$@"
  else
    cargo fuzz "$@"
  fi
}

cd "$fuzz_dir" || exit 2
if [ $# -gt 0 ]; then
  targets=("$@")
else
  mapfile -t targets < <(cargo_fuzz list)
fi
[ ${#targets[@]} -gt 0 ] || { echo "run.sh: no fuzz target" >&2; exit 2; }

# -a: debug assertions and overflow checks on, so an arithmetic overflow on
# some input is a finding rather than a silent wrap.
build=(--sanitizer "$sanitizer" -a)
echo "run.sh: building ${targets[*]} (toolchain: ${toolchain:-default}${RUSTC_BOOTSTRAP:+ with RUSTC_BOOTSTRAP=1}, sanitizer: $sanitizer)" >&2
for t in "${targets[@]}"; do
  cargo_fuzz build "${build[@]}" "$t" || { echo "run.sh: building $t failed" >&2; exit 2; }
done

mkdir -p "$log_dir"
found=0
summary=()
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t" "artifacts/$t" "$cases_dir/$t"
  log="$log_dir/$t.log"
  echo "run.sh: fuzzing $t for ${secs}s (log: $log)" >&2
  # -timeout: one input taking 10 s is a hang; -rss_limit_mb: unbounded
  # allocation shows as an oom finding.
  # dict/<target>.dict: the keys and nasty values (nan, 1e-300, 2^64 - 1, ...)
  # that mutation alone rarely spells out.
  dict=()
  [ -f "dict/$t.dict" ] && dict=("-dict=dict/$t.dict")
  # shellcheck disable=SC2086
  cargo_fuzz run "${build[@]}" "$t" "corpus/$t" -- \
    -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    ${dict[@]+"${dict[@]}"} ${FUZZ_ARGS:-} >"$log" 2>&1
  status=$?
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  new=0
  for a in artifacts/"$t"/crash-* artifacts/"$t"/oom-* artifacts/"$t"/timeout-* artifacts/"$t"/leak-*; do
    [ -f "$a" ] || continue
    dest="$cases_dir/$t/$(basename "$a")"
    if [ ! -e "$dest" ]; then
      cp "$a" "$dest"
      echo "run.sh: $t: kept $(basename "$a") as tests/fuzz_cases/$t/" >&2
      new=$((new + 1))
    fi
  done
  if [ $status -ne 0 ] || [ $new -gt 0 ]; then
    found=1
    result="FOUND (exit $status, $new new case(s)); see $log"
    grep -m1 -A1 -E 'panicked at|memory allocation of|ERROR: libFuzzer' "$log" >&2 ||
      tail -n 20 "$log" >&2
  else
    result="ok"
  fi
  summary+=("$t: ${secs}s, ${runs:-?} runs, $result")
done

echo "run.sh: summary" >&2
printf '  %s\n' "${summary[@]}" >&2
if [ $found -ne 0 ]; then
  echo "run.sh: findings are in tests/fuzz_cases/; run: cargo test --release --test fuzz_regressions" >&2
  exit 1
fi
