#!/usr/bin/env bash
# Park a paper case between working sessions (reports/paper-runs/README.md): stop its run with
# SIGINT if it is running (clogsim then writes a checkpoint of every participant and a valid
# results.h5, and exits), then archive the run directory — without the `*.previous.ckpt` files,
# which a resume never reads — as reports/paper-runs/<case>.tar.xz.
#
#   scripts/park-case.sh /work/runs/<case> [CLOGSIM]   # CLOGSIM: the clogsim binary (default
#                                                       # target/release/clogsim)
# Continue it later with `clogsim resume /work/runs/<case>` after unpacking the archive at
# /work/runs (the path the run was written from).
set -euo pipefail
cd "$(dirname "$0")/.."

dir=${1:?usage: scripts/park-case.sh /work/runs/<case> [CLOGSIM]}
clogsim=${2:-target/release/clogsim}
dir=${dir%/}
case_name=$(basename "$dir")
parent=$(dirname "$dir")
archive=reports/paper-runs/$case_name.tar.xz

[ -d "$dir/checkpoint" ] || { echo "park-case: $dir has no checkpoint/ directory: not a run directory" >&2; exit 2; }
[ -x "$clogsim" ] || { echo "park-case: $clogsim is not an executable clogsim (build it: cargo build --release)" >&2; exit 2; }

# The coordinator of this run, if one is running: `clogsim ps` lists live runs as
# "RUN SCENE PID STATE ...". The scene name is the directory's name for the paper cases.
pid=$("$clogsim" ps 2>/dev/null | awk -v s="$case_name" '$2 == s { print $3; exit }') || true
if [ -n "${pid:-}" ]; then
    echo "park-case: stopping clogsim (pid $pid) with SIGINT; it writes a checkpoint first"
    kill -INT "$pid"
    for _ in $(seq 1 600); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.5
    done
    if kill -0 "$pid" 2>/dev/null; then
        echo "park-case: clogsim (pid $pid) still running after 300 s; not archiving a half-written checkpoint" >&2
        exit 1
    fi
else
    echo "park-case: no running clogsim for scene $case_name; archiving the directory as it is"
fi

tar -C "$parent" -cf - --exclude='*.previous.ckpt' "$case_name" | xz -T2 -6 > "$archive.tmp"
mv "$archive.tmp" "$archive"
step=$(python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print(s.get("steps"), s.get("state"), "N =", s.get("n_escaped"), "/", s.get("n_capsules"))' "$dir/summary.json" 2>/dev/null || echo "?")
echo "park-case: $archive ($(du -h "$archive" | cut -f1), sha256 $(sha256sum "$archive" | cut -c1-16)…): summary says step $step"
