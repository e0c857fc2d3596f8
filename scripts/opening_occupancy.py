#!/usr/bin/env python3
"""Capsules in the opening at once, from a clogsim results.h5 (read with h5py only).

The paper (its section "Dynamics of the particle passage") explains the steeper linear stage of
N(t) at D/d = 3.25 by three capsules passing the constriction at the same time, against two at
D/d = 2.25. This counts, at every status record of /capsules/series, the capsules whose centroid
lies inside the opening (z_start <= z_c < z_exit, the constriction's extent along the flow), and
prints how often 0, 1, 2, ... capsules were in it over the linear stage (first to the ceil(3N/4)-th
escape) and over the whole run, the largest count seen, and where the capsules not yet escaped are
at the last record. "Abreast" counts the capsules in the first diameter of the opening
(z_start <= z_c < z_start + d): how many enter side by side. Last, the Taylor deformation
(L − B)/(L + B) and the streamwise speed u_z of the capsules upstream of the opening, inside it
and downstream of its exit (mean, 95th percentile and largest over all records and capsules).

    python3 scripts/opening_occupancy.py RESULTS.h5 [--start 100] [--exit 150] [--diameter 8] [--json]

Lattice units throughout (x across the channel, z along the flow).
"""

import argparse
import json
import math
import sys

import numpy as np

from capsule_results import open_capsule_results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("results", help="a clogsim results.h5")
    parser.add_argument("--start", type=float, default=100.0, help="z of the constriction entrance")
    parser.add_argument("--exit", type=float, default=None, help="z of the exit (default: /clogging exit_z)")
    parser.add_argument("--diameter", type=float, default=8.0, help="capsule diameter d")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    f = open_capsule_results(args.results)
    if f is None:
        return 2
    with f:
        exit_z = args.exit if args.exit is not None else float(f["clogging"].attrs["exit_z"])
        steps = f["capsules/series/step"][:]
        centroid = f["capsules/series/centroid"][:]  # records x capsules x 3, NaN once removed
        escape_step = f["clogging/escape_step"][:]
        deformation = f["capsules/series/taylor_deformation"][:]  # records x capsules
        speed = f["capsules/series/velocity"][:, :, 2]
    n = centroid.shape[1]
    z = centroid[:, :, 2]
    with np.errstate(invalid="ignore"):
        inside = (z >= args.start) & (z < exit_z)
        abreast = ((z >= args.start) & (z < args.start + args.diameter)).sum(axis=1)
    count = inside.sum(axis=1)
    escaped = np.sort(escape_step[escape_step >= 0])
    stages = [("whole", np.ones_like(count, dtype=bool), "whole run")]
    if len(escaped) >= 2:
        last_linear = escaped[min(len(escaped), math.ceil(3 * n / 4)) - 1]
        stages.append(("linear", (steps >= escaped[0]) & (steps <= last_linear),
                       f"steps {escaped[0]}..{last_linear} (linear stage)"))
    figures = {
        "records": int(len(steps)),
        "capsules": int(n),
        "escaped": int(len(escaped)),
        "opening_z": [args.start, exit_z],
        "waiting": [],
    }
    for key, counts in [("in_opening", count), ("abreast", abreast)]:
        figures[key] = {}
        for stage, mask, _ in stages:
            c = counts[mask]
            values, freq = np.unique(c, return_counts=True)
            figures[key][stage] = {
                "records": int(len(c)),
                "mean": float(c.mean()) if len(c) else None,
                "max": int(c.max()) if len(c) else None,
                "histogram": {str(int(v)): int(k) for v, k in zip(values, freq)},
            }
    figures["regions"] = {}
    with np.errstate(invalid="ignore"):
        regions = [("upstream", z < args.start), ("opening", inside), ("downstream", z >= exit_z)]
    for name, mask in regions:
        d, u = deformation[mask], speed[mask]
        keep = np.isfinite(d) & np.isfinite(u)
        d, u = d[keep], u[keep]
        figures["regions"][name] = {
            "samples": int(len(d)),
            "taylor_mean": float(d.mean()) if len(d) else None,
            "taylor_p95": float(np.percentile(d, 95)) if len(d) else None,
            "taylor_max": float(d.max()) if len(d) else None,
            "speed_z_mean": float(u.mean()) if len(u) else None,
        }
    last = centroid[-1]
    for i in range(n):
        if escape_step[i] < 0:
            figures["waiting"].append({"capsule": i, "centroid": [float(v) for v in last[i]]})
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"{args.results}: {len(steps)} records, steps {steps[0]}..{steps[-1]}, {n} capsules, "
          f"{len(escaped)} escaped; opening z in [{args.start:g}, {exit_z:g})")
    for key, what in [("in_opening", "in the opening"), ("abreast", f"abreast (first {args.diameter:g} of it)")]:
        print(f" {what}:")
        for stage, _, label in stages:
            h = figures[key][stage]
            if h["records"] == 0:
                continue
            parts = "  ".join(f"{v}: {100.0 * k / h['records']:5.1f} %" for v, k in h["histogram"].items())
            print(f"  {label:<34} records {h['records']:5d}  mean {h['mean']:4.2f}  max {h['max']}   {parts}")
    print(" Taylor deformation and streamwise speed (all records and capsules):")
    for name, r in figures["regions"].items():
        if r["samples"]:
            print(f"  {name:<11} samples {r['samples']:6d}  D mean {r['taylor_mean']:.3f}  p95 {r['taylor_p95']:.3f}"
                  f"  max {r['taylor_max']:.3f}   u_z mean {r['speed_z_mean']:.2e} per step")
    if figures["waiting"]:
        print(f"  not escaped at step {steps[-1]}: " + ", ".join(
            f"#{w['capsule']} (x {w['centroid'][0]:.1f}, y {w['centroid'][1]:.1f}, z {w['centroid'][2]:.1f})"
            for w in figures["waiting"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
