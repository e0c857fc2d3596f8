#!/usr/bin/env python3
"""Two capsule runs side by side, step for step: N(t), the flow rate Q and the state of the clog
criterion (τ, time since the last progress) at the same steps — e.g. a paper case with and
without contact friction (reports/paper-runs/README.md).

  scripts/compare_runs.py A.h5 B.h5 [--steps 100000,200000] [--json]   # default: every 10⁵ steps both have

Each value is that of the record nearest the step (records every run.status_interval steps).
A running run's file can be read with HDF5_USE_FILE_LOCKING=FALSE.
"""

import argparse
import json
import sys

from capsule_results import nearest_record, open_capsule_results, parse_steps


def nearest(steps, values, step):
    """The value of the record nearest `step`."""
    return values[nearest_record(steps, step)]


def read(path):
    f = open_capsule_results(path, ("clogging", "timeseries/flow_rate"))
    if f is None:
        return None
    with f:
        c = f["clogging"]
        return {
            "q_step": f["timeseries/step"][:],
            "q": f["timeseries/flow_rate"][:],
            "c_step": c["step"][:],
            "n": c["escapees"][:],
            "tau": c["flow_throughs"][:],
            "since": c["since_progress"][:],
        }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("a", help="a clogsim results.h5")
    parser.add_argument("b", help="another clogsim results.h5")
    parser.add_argument("--steps", help="comma-separated steps")
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    args = parser.parse_args()
    runs = [read(args.a), read(args.b)]
    if None in runs:
        return 2
    last = min(int(r["c_step"][-1]) for r in runs)
    if args.steps:
        steps = parse_steps(args.steps)
        if steps is None:
            return 2
    else:
        steps = list(range(100000, last + 1, 100000)) or [last]
    table = []
    for s in steps:
        row = {"step": s}
        for key in ("n", "tau", "since"):
            row[key] = [float(nearest(r["c_step"], r[key], s)) for r in runs]
        row["n"] = [int(n) for n in row["n"]]
        row["q"] = [float(nearest(r["q_step"], r["q"], s)) for r in runs]
        table.append(row)
    if args.json:
        print(json.dumps({"last_common_step": last, "rows": table}))
        return 0
    print(f"A = {args.a}\nB = {args.b}\n(both up to step {last})")
    print(f"{'step':>9}  {'N A':>4} {'N B':>4}  {'Q A':>10} {'Q B':>10}  {'τ A':>6} {'τ B':>6}  "
          f"{'still A':>7} {'still B':>7}")
    for r in table:
        (na, nb), (qa, qb), (ta, tb), (sa, sb) = r["n"], r["q"], r["tau"], r["since"]
        print(f"{r['step']:>9}  {na:>4} {nb:>4}  {qa:>10.4e} {qb:>10.4e}  {ta:>6.2f} {tb:>6.2f}  "
              f"{sa:>7.2f} {sb:>7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
