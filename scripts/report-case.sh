#!/usr/bin/env bash
# Files the figures of a decided paper case into reports/paper-runs/ (reports/paper-runs/README.md):
# the PNGs drawn again from its results.h5 (`clogsim plot`), summary.json, the replayed clog
# decision per window on both clocks and with the conservative and the in-line watch rules (`clogsim decide`),
# the capsules in the opening and at the entrance (scripts/opening_occupancy.py), the episodes of
# the front row in the mouth of the opening and its jams (scripts/mouth_episodes.py), and the whole
# results.h5, xz-compressed.
#
#   scripts/report-case.sh RUN_DIR [CLOGSIM] [DEST]
#     RUN_DIR  a run's output directory (results.h5, summary.json); its name is the case name
#     CLOGSIM  the clogsim binary (default target/release/clogsim)
#     DEST     where the files go (default reports/paper-runs)
#
# Writes DEST/<case>-escapees.png, -top-view.png, -summary.json, -decide.txt, -occupancy.txt and
# -results.h5.xz, and prints them. It refuses a run that is still running (its results.h5 would
# be cut at an arbitrary record) or that is not decided (state running or undecided), unless
# REPORT_UNDECIDED=1 is set, for a look at a case under way.
set -euo pipefail
cd "$(dirname "$0")/.."

dir=${1:?usage: scripts/report-case.sh RUN_DIR [CLOGSIM] [DEST]}
clogsim=${2:-target/release/clogsim}
dest=${3:-reports/paper-runs}
dir=${dir%/}
case_name=$(basename "$dir")
results=$dir/results.h5

[ -f "$results" ] || { echo "report-case: $results not found: not a run directory" >&2; exit 2; }
[ -f "$dir/summary.json" ] || { echo "report-case: $dir/summary.json not found (a run writes it when it stops; resume or stop the run first)" >&2; exit 2; }
[ -x "$clogsim" ] || { echo "report-case: $clogsim is not an executable clogsim (build it: cargo build --release)" >&2; exit 2; }
python=python3
[ -x .venv/bin/python3 ] && python=.venv/bin/python3
"$python" -c 'import h5py, numpy' 2>/dev/null || { echo "report-case: $python lacks h5py/numpy (run scripts/python-env.sh)" >&2; exit 2; }

if "$clogsim" ps 2>/dev/null | awk -v s="$case_name" '$2 == s { found = 1 } END { exit !found }'; then
    echo "report-case: $case_name is still running (clogsim ps); park it or let it decide first" >&2
    exit 1
fi
state=$("$python" -c 'import json,sys; print(json.load(open(sys.argv[1])).get("state", "?"))' "$dir/summary.json")
case $state in
    evacuated | clogged) ;;
    *)
        if [ "${REPORT_UNDECIDED:-0}" != 1 ]; then
            echo "report-case: $case_name is $state, not decided (set REPORT_UNDECIDED=1 to file it anyway)" >&2
            exit 1
        fi
        ;;
esac

mkdir -p "$dest"
plots=$(mktemp -d)
trap 'rm -rf "$plots"' EXIT
"$clogsim" plot "$results" --out "$plots" --moments 4 >/dev/null
cp "$plots/escapees.png" "$dest/$case_name-escapees.png"
cp "$plots/top-view.png" "$dest/$case_name-top-view.png"
cp "$dir/summary.json" "$dest/$case_name-summary.json"
{
    echo "# clogsim decide, replayed on $results ($(date -u +%Y-%m-%d))"
    for clock in free-flow flow; do
        echo "\$ clogsim decide $case_name --clock $clock --window 1,2,5"
        "$clogsim" decide "$results" --clock "$clock" --window 1,2,5
        echo "\$ clogsim decide $case_name --clock $clock --window 5 --watch upstream"
        "$clogsim" decide "$results" --clock "$clock" --window 5 --watch upstream | grep " window 5 t_c: "
        echo "\$ clogsim decide $case_name --clock $clock --window 5 --watch opening"
        "$clogsim" decide "$results" --clock "$clock" --window 5 --watch opening | grep -v "recorded state"
    done
} >"$dest/$case_name-decide.txt"
"$python" scripts/opening_occupancy.py "$results" >"$dest/$case_name-occupancy.txt"
"$python" scripts/mouth_episodes.py "$results" >"$dest/$case_name-mouth.txt"
xz -T2 -6 -c "$results" >"$dest/$case_name-results.h5.xz"
for f in escapees.png top-view.png summary.json decide.txt occupancy.txt mouth.txt results.h5.xz; do
    echo "report-case: $dest/$case_name-$f ($(du -h "$dest/$case_name-$f" | cut -f1))"
done
