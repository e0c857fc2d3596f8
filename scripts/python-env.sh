#!/usr/bin/env bash
# Creates .venv with h5py and numpy, used by the tests that read our HDF5 output with h5py
# (a reader we did not write); with VTK, whose XDMF reader (the one behind ParaView's "Xdmf
# Reader") the tests point at our results.xmf and capsules.xmf (a 140 MB download, 570 MB
# installed); and with the pinned iceoryx2 of examples/python/requirements.txt, used by the
# Python membrane participant and its test (tests/tests/python_participant.rs).
# An existing .venv that lacks one of them (or has another iceoryx2 or VTK) is topped up. Without
# python3 the tests skip those checks and say so.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v python3 >/dev/null 2>&1; then
  echo "clogsim: python3 not found: the h5py and VTK cross-checks of results.h5 and the Python participant test will be skipped" >&2
  exit 0
fi
if [ ! -x .venv/bin/python3 ]; then
  python3 -m venv .venv
fi
vtk_pin=9.7.2
iceoryx2_pin=$(sed -n 's/^iceoryx2==\([^ ]*\).*/\1/p' examples/python/requirements.txt)
if ! .venv/bin/python3 -c "
import sys, h5py, numpy, iceoryx2, vtkmodules.vtkIOXdmf2
from importlib.metadata import version
sys.exit(version('iceoryx2') != '$iceoryx2_pin' or version('vtk') != '$vtk_pin')" 2>/dev/null; then
  .venv/bin/python3 -m pip install -q --disable-pip-version-check \
    "h5py==3.16.0" "vtk==$vtk_pin" -r examples/python/requirements.txt
fi
