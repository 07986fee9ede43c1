#!/usr/bin/env bash
# Fingerprint of the meshes a lumenmesh binary makes: every phantom preset at
# two spacings and both dtypes (u8 mask, i16 CT), meshed with the hex exports.
# Prints one line per output file: sha256 and case/file (report.json and
# rings.jsonl are left out: they carry timings). Two binaries that print the
# same lines make the same meshes byte for byte, so a refactor is checked with
#   hil/fingerprint.sh old-binary > before.txt
#   hil/fingerprint.sh target/release/lumenmesh > after.txt
#   diff before.txt after.txt
set -euo pipefail
bin=$(realpath "${1:?usage: hil/fingerprint.sh LUMENMESH_BINARY}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for preset in straight oblique curved stenosis urethra elliptic; do
  for spacing in 0.6,0.6,1.0 0.7,0.7,1.5; do
    for dtype in u8 i16; do
      case="$preset-$spacing-$dtype"
      "$bin" phantom "$preset" --out "$work/$case/series" --spacing "$spacing" \
        --dtype "$dtype" >/dev/null 2>&1
      if "$bin" mesh "$work/$case/series" --out "$work/$case/out" \
        --export vts,vtp,ply,obj,csv,openfoam,plot3d,vtu >/dev/null 2>"$work/$case.err"; then
        (cd "$work/$case/out" && find . -type f \
          ! -name report.json ! -name rings.jsonl -print0 | sort -z |
          xargs -0 sha256sum | sed "s|  \./|  $case/|")
      else
        echo "FAILED  $case/$(tail -1 "$work/$case.err")"
      fi
    done
  done
done
