#!/usr/bin/env python3
"""Where the capsules of a few-capsule run stand against the opening, record by record: each
capsule's centroid x and z, and how far the capsules' mean x is off the opening's centre line —
the tilt of a pair arched across the mouth (reports/paper-runs/README.md, "Does a two-capsule
arch hold in this model?", and docs/CLOGGING.md, "Friction").

  scripts/pair_offset.py RESULTS.h5 [--steps 6000,20000,50000] [--json]   # default: ten records spread evenly

Geometry from the scene stored in the file (as scripts/mouth_episodes.py reads it); lengths in
lattice units, z relative to the block faces (z − z_face: negative in front of the opening).
A capsule past the constriction exit (an escapee, /clogging/escape_step) is shown as `gone`.
"""

import argparse
import json
import sys

from capsule_results import nearest_record, open_capsule_results, parse_steps
from mouth_episodes import geometry


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("results", help="a clogsim results.h5")
    parser.add_argument("--steps", help="comma-separated steps (the nearest record of each)")
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    args = parser.parse_args()
    f = open_capsule_results(args.results)
    if f is None:
        return 2
    with f:
        try:
            x_lo, x_hi, z_face, _ = geometry(f, args.results)
        except ValueError as e:
            print(f"{args.results}: cannot read the opening from the scene: {e}", file=sys.stderr)
            return 2
        steps = f["capsules/series/step"][:]
        centroid = f["capsules/series/centroid"][:]
        escape = f["clogging/escape_step"][:]
    mid = 0.5 * (x_lo + x_hi)
    n = len(steps)
    if args.steps:
        wanted = parse_steps(args.steps)
        if wanted is None:
            return 2
        rows = [nearest_record(steps, s) for s in wanted]
    else:
        rows = sorted({round(k * (n - 1) / 9) for k in range(10)})
    table = []
    for i in rows:
        capsules, xs = [], []
        for k in range(centroid.shape[1]):
            gone = 0 <= escape[k] <= steps[i]
            x, _, z = centroid[i, k]
            if gone or x != x:
                capsules.append(None)
            else:
                capsules.append({"x": float(x), "z_from_face": float(z - z_face)})
                xs.append(float(x))
        offset = sum(xs) / len(xs) - mid if xs else None
        table.append({"step": int(steps[i]), "offset": offset, "capsules": capsules})
    if args.json:
        print(json.dumps({"opening_x": [x_lo, x_hi], "face_z": z_face, "rows": table}))
        return 0
    print(f"{args.results}: opening x ∈ [{x_lo}, {x_hi}] (centre {mid}), block faces at z = {z_face}")
    for row in table:
        cells = [f"#{k} gone" if c is None else f"#{k} x = {c['x']:.3f} z − z_face = {c['z_from_face']:+.3f}"
                 for k, c in enumerate(row["capsules"])]
        offset = "—" if row["offset"] is None else f"{row['offset']:+.3f}"
        print(f"  step {row['step']:>8}: mean x − centre = {offset};  " + ";  ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
