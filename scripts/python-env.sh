#!/usr/bin/env bash
# Creates .venv with h5py and numpy, used by the tests that read our HDF5 output with h5py
# (a reader we did not write). Without python3 the tests skip that check and say so.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v python3 >/dev/null 2>&1; then
  echo "clogsim: python3 not found: the h5py cross-check of results.h5 will be skipped" >&2
  exit 0
fi
if [ ! -x .venv/bin/python3 ] || ! .venv/bin/python3 -c "import h5py, numpy" 2>/dev/null; then
  python3 -m venv .venv
  .venv/bin/python3 -m pip install -q --disable-pip-version-check "h5py==3.16.0" "numpy>=2,<3"
fi
