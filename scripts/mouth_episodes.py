#!/usr/bin/env python3
"""Who sits in the mouth of the opening, for how long, and how much of it they leave free,
from a clogsim results.h5 (read with h5py only).

A clog in the paper (SPEC.md §6) is an arch at the constriction entrance: capsules in the front
row, pressed against the block faces and each other, leaving no gap a capsule could pass. This
follows that front row through a run. The geometry comes from the scene stored in the file
(root attribute `scene`): opening of D nodes centred in x (fluid nodes left .. left + D − 1 with
left = (W − D) // 2, so its faces lie at x = left − ½ and left + D − ½), block front face at
z_face = start − ½, capsule radius r.

- **In the mouth** at a record: a capsule whose centroid has z in [z_face − 1.5 r, z_face + r)
  (touching the block faces, or at most r into the opening) and whose body at rest overlaps the
  opening across x (|x − x_mid| < D/2 + r). Its *place* is `in` (centroid between the faces) or
  `left` / `right` (centroid beside the opening: the capsule rests on a block face, in a corner
  of the entrance, and covers part of the opening).
- **Free width**: the longest stretch of [left − ½, left + D − ½] not covered by the mouth
  capsules' rest bodies [x − r, x + r] (y ignored). Below d = 2r no capsule of rest size can
  enter beside them.
- **Jammed**: two or more capsules in the mouth side by side (centroids at least r apart
  across x: not one file) leaving a free width below d — each stands in the others' way, as
  the capsules of an arch do; none enters without another moving aside or
  one of them squeezing (a single capsule in the mouth is passing, or plugging it alone when
  D < d, and is not counted).
- **Episodes**: maximal stretches of records with the same set of capsules in the mouth. Each
  is printed (those lasting at least --min-steps) with its length in steps and in free-flow
  times t_c = V_c/Q_free (docs/CLOGGING.md; V_c from /clogging, Q_free the highest flow rate in
  /timeseries/flow_rate — the same unit for every run, whichever clock it decided on), the capsules with place and x at
  its start, the smallest free width seen in it, whether it was jammed, and how it ended: who left the mouth (into the
  opening, z ≥ z_face + r; sideways or back) and who arrived.
- **Jams**: maximal stretches of jammed records, whoever the capsules (one may leave and another
  take its place while the mouth stays jammed): how many, the longest, and how each ended.

    python3 scripts/mouth_episodes.py RESULTS.h5 [--min-steps 20000] [--json]

Lattice units throughout (x across the channel, z along the flow).
"""

import argparse
import json
import sys

import numpy as np

from capsule_results import open_capsule_results

try:
    import tomllib
except ImportError:  # Python < 3.11
    tomllib = None


def geometry(f, name):
    """(left face x, right face x, z_face, r) of the opening from the scene in `f`, or an error."""
    if tomllib is None:
        raise ValueError("reading the scene needs Python ≥ 3.11 (tomllib)")
    text = f.attrs.get("scene")
    if text is None:
        raise ValueError(f"{name}: no root attribute `scene` (not a clogsim results file)")
    if isinstance(text, bytes):
        text = text.decode()
    scene = tomllib.loads(str(text))
    g = scene.get("geometry", {})
    c = g.get("constriction")
    caps = scene.get("capsules")
    if c is None or caps is None:
        raise ValueError(f"{name}: the scene has no [geometry.constriction] or no [capsules]")
    r = float(caps["radius"])
    if "width" in c:
        d_open = int(c["width"])
    else:
        d_open = int(round(float(c["width_ratio"]) * 2.0 * r))
    left = (int(g["width"]) - d_open) // 2
    return left - 0.5, left + d_open - 0.5, float(c["start"]) - 0.5, r


def free_width(lo, hi, xs, r):
    """The longest part of [lo, hi] not covered by any [x − r, x + r]."""
    covers = sorted((x - r, x + r) for x in xs)
    best, at = 0.0, lo
    for a, b in covers:
        if a > at:
            best = max(best, min(a, hi) - at)
        at = max(at, b)
        if at >= hi:
            break
    return max(best, hi - at) if at < hi else best


def runs(values):
    """(start, end) index pairs, end exclusive, of the maximal stretches of equal consecutive
    `values` (compared with `==`, or element-wise for arrays)."""
    start = 0
    for k in range(1, len(values) + 1):
        if k == len(values) or not np.array_equal(values[k], values[start]):
            yield start, k
            start = k


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("results", help="a clogsim results.h5")
    parser.add_argument("--min-steps", type=int, default=20000,
                        help="print episodes at least this long (steps; default 20000)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    f = open_capsule_results(args.results, ("capsules/series/centroid", "clogging", "timeseries/flow_rate"))
    if f is None:
        return 2
    with f:
        try:
            x_lo, x_hi, z_face, r = geometry(f, args.results)
        except (ValueError, KeyError, TypeError) as e:
            print(f"{args.results}: cannot read the opening from the scene: {e}", file=sys.stderr)
            return 2
        steps = f["capsules/series/step"][:]
        centroid = f["capsules/series/centroid"][:]  # records x capsules x 3, NaN once removed
        flow = f["timeseries/flow_rate"][:]
        opening_volume = float(f["clogging"].attrs["opening_volume"])
    # Steps in free-flow times of the opening, t_c = V_c / Q_free.
    q_free = float(np.nanmax(flow)) if len(flow) else float("nan")
    steps_per_tc = opening_volume / q_free if q_free > 0 else float("nan")
    tau = steps / steps_per_tc
    x_mid = 0.5 * (x_lo + x_hi)
    x, z = centroid[:, :, 0], centroid[:, :, 2]
    with np.errstate(invalid="ignore"):
        in_mouth = (z >= z_face - 1.5 * r) & (z < z_face + r) & (np.abs(x - x_mid) < 0.5 * (x_hi - x_lo) + r)

    def place(xc):
        return "in" if x_lo <= xc <= x_hi else ("left" if xc < x_lo else "right")

    widths = np.array([free_width(x_lo, x_hi, x[k, in_mouth[k]], r) for k in range(len(steps))])
    counts = in_mouth.sum(axis=1)
    spread = np.array([np.ptp(x[k, in_mouth[k]]) if counts[k] >= 2 else 0.0 for k in range(len(steps))])
    jam = (counts >= 2) & (spread >= r) & (widths < 2.0 * r)
    def stretch(start, end):
        """The common fields of a stretch of records start..end − 1."""
        return {"from_step": int(steps[start]), "to_step": int(steps[end - 1]),
                "steps": int(steps[end - 1] - steps[start]),
                "flow_throughs": float(tau[end - 1] - tau[start])}

    def left_mouth(start, end):
        """The capsules in the mouth at record start that are out of it at record end, with
        where they went: into the opening, removed, or aside (sideways or back)."""
        gone = np.flatnonzero(in_mouth[start] & ~in_mouth[end])
        return [{"capsule": int(i),
                 "to": "removed" if not np.isfinite(z[end, i])
                 else ("opening" if z[end, i] >= z_face + r else "aside")} for i in gone]

    n_records = len(steps)
    episodes = []
    for start, end in runs(in_mouth):
        ended = None
        if end < n_records:
            ended = {"step": int(steps[end]), "left": left_mouth(start, end),
                     "arrived": [int(i) for i in np.flatnonzero(in_mouth[end] & ~in_mouth[start])]}
        episodes.append({
            **stretch(start, end),
            "capsules": [{"capsule": int(i), "place": place(x[start, i]), "x": float(x[start, i]),
                          "z": float(z[start, i])} for i in np.flatnonzero(in_mouth[start])],
            "min_free_width": float(widths[start:end].min()),
            "jammed": bool(jam[start:end].all()),
            "ended": ended,
        })
    jams = []
    for start, end in runs(jam):
        if not jam[start]:
            continue
        ended = None
        if end < n_records:
            ended = {"step": int(steps[end]),
                     "into_opening": [g["capsule"] for g in left_mouth(end - 1, end)
                                      if g["to"] == "opening"]}
        jams.append({**stretch(start, end), "ended": ended})
    figures = {
        "records": int(len(steps)),
        "opening_x": [x_lo, x_hi],
        "face_z": z_face,
        "radius": r,
        "steps_per_flow_through": steps_per_tc,
        "records_with": {str(n): int((counts == n).sum()) for n in range(int(counts.max()) + 1)},
        "jammed_records": int(jam.sum()),
        "jams": jams,
        "longest_jam": max(jams, key=lambda e: e["steps"]) if jams else None,
        "episodes": episodes,
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"{args.results}: {len(steps)} records, steps {steps[0]}..{steps[-1]}; opening x in "
          f"[{x_lo:g}, {x_hi:g}], block face z = {z_face:g}, r = {r:g}; t_c = V_c/Q_free = "
          f"{steps_per_tc:.4g} steps")
    print("  capsules in the mouth: " + "  ".join(
        f"{n}: {100.0 * c / len(steps):5.1f} %" for n, c in figures["records_with"].items()))
    print(f"  jammed (≥ 2 side by side, free width < d = {2 * r:g}): {figures['jammed_records']} of "
          f"{len(steps)} records")
    print(f"  episodes of at least {args.min_steps} steps (capsule place x at the start):")
    for e in episodes:
        if e["steps"] < args.min_steps or not e["capsules"]:
            continue
        who = ", ".join(f"#{c['capsule']} {c['place']} {c['x']:.1f}" for c in e["capsules"])
        end = "to the end of the file"
        if e["ended"]:
            parts = [f"#{l['capsule']} {l['to']}" for l in e["ended"]["left"]]
            parts += [f"#{i} arrived" for i in e["ended"]["arrived"]]
            end = f"ended at {e['ended']['step']}: " + ", ".join(parts)
        flag = "  JAMMED" if e["jammed"] else ""
        print(f"  {e['from_step']:>9}..{e['to_step']:<9} {e['steps']:>8} steps {e['flow_throughs']:5.2f} t_c  "
              f"{who}  free ≥ {e['min_free_width']:.1f}{flag}; {end}")
    if jams:
        e = figures["longest_jam"]
        ended = [j["ended"] for j in jams if j["ended"]]
        into = sum(1 for x in ended if x["into_opening"])
        if e["ended"] is None:
            how = ", to the end of the file"
        else:
            how = f", ended at {e['ended']['step']}"
            if e["ended"]["into_opening"]:
                how += " by #" + ", #".join(map(str, e["ended"]["into_opening"])) + " going into the opening"
        print(f"  jams: {len(jams)}; longest {e['steps']} steps ({e['flow_throughs']:.2f} t_c), "
              f"{e['from_step']}..{e['to_step']}{how}")
        print(f"  of the {len(ended)} jams that ended, {into} ended with a capsule of the mouth going into the opening")
        long_jams = [j for j in jams if j["flow_throughs"] >= 0.5]
        if long_jams:
            print("  jams of 0.5 t_c or more: " + ", ".join(
                f"{j['from_step']}..{j['to_step']} ({j['flow_throughs']:.2f})" for j in long_jams))
    return 0


if __name__ == "__main__":
    sys.exit(main())
