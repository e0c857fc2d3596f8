#!/usr/bin/env bash
# Draws the state diagram, the escapee curves and the T_evac scalings of every paper case filed
# in reports/paper-runs/ (`clogsim diagram`): the decided cases' <case>-results.h5.xz and the
# parked cases' <case>.tar.xz (their results.h5 so far), read from a scratch copy.
#
#   scripts/paper-diagram.sh [CLOGSIM] [DEST]
#     CLOGSIM  the clogsim binary (default target/release/clogsim)
#     DEST     where the figures and diagram.csv go (default reports/paper-runs/diagram)
#
# A case filed both ways (parked and decided) is read once, from its decided results. The
# results column of diagram.csv is written relative to the scratch copy: <case>/results.h5.
set -euo pipefail
cd "$(dirname "$0")/.."

clogsim=${1:-target/release/clogsim}
dest=${2:-reports/paper-runs/diagram}
[ -x "$clogsim" ] || { echo "paper-diagram: $clogsim is not an executable clogsim (build it: cargo build --release)" >&2; exit 2; }

scratch=$(mktemp -d "${TMPDIR:-/tmp}/paper-diagram.XXXXXX")
trap 'rm -rf "$scratch"' EXIT
inputs=()
shopt -s nullglob
for packed in reports/paper-runs/*-results.h5.xz; do
    case_name=$(basename "$packed" -results.h5.xz)
    mkdir -p "$scratch/$case_name"
    xz -dc "$packed" > "$scratch/$case_name/results.h5"
    inputs+=("$scratch/$case_name")
done
for archive in reports/paper-runs/*.tar.xz; do
    case_name=$(basename "$archive" .tar.xz)
    [ -d "$scratch/$case_name" ] && continue
    tar -C "$scratch" -xJf "$archive" "$case_name/results.h5"
    inputs+=("$scratch/$case_name")
done
[ ${#inputs[@]} -gt 0 ] || { echo "paper-diagram: no results in reports/paper-runs/" >&2; exit 2; }
# One order whatever the shell's glob order: by case name.
mapfile -t inputs < <(printf '%s\n' "${inputs[@]}" | sort)
"$clogsim" diagram "${inputs[@]}" --out "$dest" | tee "$scratch/summary.txt"
# The printed table and fits beside the figures, without the scratch paths.
grep -v "^$scratch" "$scratch/summary.txt" > "$dest/diagram.txt"
sed -i "s|$scratch/||g" "$dest/diagram.csv"
echo "$dest/diagram.txt"
