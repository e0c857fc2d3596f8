"""Opening a clogsim results.h5 of a capsule run with a constriction, for the analysis scripts
beside this file (h5py only)."""

import sys

import h5py


def open_capsule_results(path, needs=("capsules/series/centroid", "clogging")):
    """The open h5py file at `path`, or None after saying on stderr why it cannot serve (not HDF5;
    without the datasets and groups in `needs`, as a run without capsules or without a
    constriction; or without a capsule record yet)."""
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        print(f"{path}: cannot open as HDF5 ({e})", file=sys.stderr)
        return None
    missing = [n for n in needs if n not in f]
    if missing:
        f.close()
        print(f"{path}: no /{', /'.join(missing)} (not a capsule run with a constriction)",
              file=sys.stderr)
        return None
    if "capsules/series/step" not in f or f["capsules/series/step"].shape[0] == 0:
        f.close()
        print(f"{path}: no capsule records yet", file=sys.stderr)
        return None
    return f


def parse_steps(text):
    """The whole steps of a comma-separated `--steps` value, or None after saying on stderr why
    it is not one."""
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        print(f"--steps {text}: give whole steps separated by commas", file=sys.stderr)
        return None


def nearest_record(steps, step):
    """The index of the record nearest `step` in the record steps `steps`."""
    return min(range(len(steps)), key=lambda i: abs(int(steps[i]) - step))
