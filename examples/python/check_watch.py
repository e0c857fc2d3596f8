#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""check_watch.py: run a scene with clogsim and check what watch.py sees of it.

    check_watch.py CLOGSIM SCENE [--set run.steps=4000 ...] [--out DIR] [--keep] [--timeout S]

Starts `CLOGSIM run SCENE --out DIR --quiet [--set ...]`, finds the run through its observables
service (the run whose coordinator pid is the process started), joins it mid-run with the
functions of watch.py (after its first sample past step 0), collects every sample until the run
ends, and checks:
  - each sample passes watch.py's header checks (magic, version 4, kind 11, run id, payload
    length = initial_capsules x columns);
  - steps increase (the final sample may repeat the last step) and are multiples of the
    observables interval (run.observables_interval, default run.status_interval), but for the
    final one;
  - initial_capsules = the scene's capsules.count, constant; the rows not NaN = present;
    escapees never decrease, present never increases;
  - the capsules move downstream: the mean centroid z of the capsules present in the first and
    the last sample increases;
  - the phases run 2 ... 2 then end in 3 (finished), and clogsim exits 0;
  - if h5py is importable: at two sampled steps the payload equals results.h5
    /capsules/series/* bit for bit (header figures vs /clogging and /timeseries: reported);
    the final sample is compared too, a difference is a warning (an error with --strict-final):
    when the last step is not a multiple of the interval, clogsim 0.1.0 (protocol 4) sends the
    final sample with the values of the last periodic one.
Exit status 0 when all hold, 1 with a message naming the first failed check, 2 on bad usage.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import watch  # noqa: E402


class CheckFailed(Exception):
    pass


def fail(msg: str):
    raise CheckFailed(msg)


def bits(v: float) -> bytes:
    return struct.pack("<d", v)


def same_bits(a, b) -> bool:
    return bits(float(a)) == bits(float(b))


# ---------------------------------------------------------------------------------------------
# The scene's numbers we need (file + --set overrides)

def _parse_value(text: str):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text.strip('"')


def scene_numbers(path: str, sets: list) -> dict:
    """capsules.count, run.steps, run.status_interval, run.observables_interval of the scene."""
    try:
        import tomllib
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except ImportError:  # Python < 3.11: a minimal reader of `key = value` under [table]
        doc = {}
        cur = doc
        with open(path, encoding="utf-8") as f:
            for line in f:
                line = line.split("#", 1)[0].strip()
                m = re.fullmatch(r"\[([A-Za-z0-9_.]+)\]", line)
                if m:
                    cur = doc
                    for part in m.group(1).split("."):
                        cur = cur.setdefault(part, {})
                    continue
                m = re.fullmatch(r"([A-Za-z0-9_]+)\s*=\s*(.+)", line)
                if m:
                    cur[m.group(1)] = _parse_value(m.group(2))
    for s in sets:
        key, _, value = s.partition("=")
        cur = doc
        parts = key.strip().split(".")
        for part in parts[:-1]:
            cur = cur.setdefault(part, {})
        cur[parts[-1]] = _parse_value(value)
    run = doc.get("run", {})
    status = int(run.get("status_interval", 0) or 0)
    obs = run.get("observables_interval")
    return {
        "capsules": int(doc.get("capsules", {}).get("count", 0) or 0),
        "steps": run.get("steps"),
        "status_interval": status,
        "observables_interval": int(obs) if obs is not None else status,
    }


# ---------------------------------------------------------------------------------------------

def collect(proc: subprocess.Popen, timeout: float, log) -> tuple:
    """Finds the run of `proc`, joins it mid-run and collects its samples until it ends."""
    deadline = time.monotonic() + timeout

    def mine(r):
        return r.latest.pid == proc.pid

    run = None
    while run is None:
        if proc.poll() is not None:
            fail(f"clogsim exited (status {proc.returncode}) before its observables appeared")
        try:
            run = watch.wait_for_run(mine, timeout=2.0)
        except watch.NoRunYet:
            if time.monotonic() > deadline:
                fail("no observables service of the started clogsim appeared in time")
    log(f"found run {run.run_id} (scene {run.scene}, pid {run.pid}) at step {run.latest.step}, "
        f"phase {run.latest.phase_name}, clog clock {run.clock}")
    # The demo has a clog criterion on the default clock: its observables say which, the unit
    # of tau (docs/PROTOCOL.md, "Observables").
    if run.clock != "free-flow":
        fail(f"the observables of run {run.run_id} carry the clog clock {run.clock!r}, "
             f"expected 'free-flow' (attribute {watch.CLOCK_ATTRIBUTE})")

    # Join mid-run: wait (with a first subscriber) until the run is past its first interval,
    # then attach a fresh one, which must be handed the current sample (history 1).
    with watch.Watcher(run.run_id) as probe:
        while True:
            obs = probe.latest(timeout=10.0)
            if obs.terminal:
                fail(f"run {run.run_id} ended (step {obs.step}, {obs.phase_name}) before "
                     f"check_watch could join it mid-run: give it more steps")
            if obs.phase == 2 and obs.step > 0:
                break
            if time.monotonic() > deadline:
                fail("the run did not get past its first observables interval in time")
            time.sleep(0.05)
    samples = []
    with watch.Watcher(run.run_id) as w:
        try:
            for obs in w.follow(first_timeout=5.0):
                samples.append(obs)
                if time.monotonic() > deadline:
                    fail(f"the run did not end within {timeout:.0f} s "
                         f"(last: step {obs.step}, {obs.phase_name})")
        except watch.RunEnded as e:
            fail(str(e))
    log(f"joined at step {samples[0].step}; {len(samples)} samples up to step "
        f"{samples[-1].step} ({samples[-1].phase_name})")
    return run, samples


def verify(samples: list, numbers: dict, out_dir: str, log, strict_final: bool = False):
    first, last = samples[0], samples[-1]
    interval = numbers["observables_interval"]
    n0 = first.initial_capsules

    if first.step == 0 or first.phase != 2:
        fail(f"joined at step {first.step} ({first.phase_name}): not mid-run")
    # steps
    for a, b in zip(samples, samples[1:]):
        if b.step < a.step or (b.step == a.step and not b.terminal):
            fail(f"steps do not increase: {a.step} ({a.phase_name}) then {b.step} "
                 f"({b.phase_name})")
    if interval > 0:
        for s in samples[:-1]:
            if s.step % interval and s.step != s.total_steps:
                fail(f"step {s.step} is not a multiple of the observables interval {interval}")
    # phases
    phases = [s.phase for s in samples]
    if any(p != 2 for p in phases[:-1]):
        fail(f"phase sequence {phases}: expected running (2) until the final sample")
    if last.phase != 3:
        fail(f"the run ended in phase {last.phase} ({last.phase_name}), expected 3 (finished)")
    # capsules
    if n0 != numbers["capsules"]:
        fail(f"initial_capsules = {n0}, the scene has capsules.count = {numbers['capsules']}")
    for s in samples:
        if s.initial_capsules != n0 or s.columns != watch.COLUMNS:
            fail(f"step {s.step}: initial_capsules {s.initial_capsules} / columns {s.columns} "
                 f"changed (first: {n0} / {watch.COLUMNS})")
        rows = sum(1 for r in s.rows() if r is not None)
        if rows != s.present:
            fail(f"step {s.step}: {rows} rows not NaN, header says present = {s.present}")
        if s.total_steps != first.total_steps or s.pid != first.pid:
            fail(f"step {s.step}: total_steps / pid changed")
    for a, b in zip(samples, samples[1:]):
        if b.escapees < a.escapees:
            fail(f"escapees went down: {a.escapees} at step {a.step}, {b.escapees} at {b.step}")
        if b.present > a.present:
            fail(f"present went up: {a.present} at step {a.step}, {b.present} at {b.step}")
    if n0 > 0:
        both = [k for k in range(n0) if first.row(k) is not None and last.row(k) is not None]
        if both:
            dz = [last.row(k)[2] - first.row(k)[2] for k in both]
            mean = sum(dz) / len(dz)
            log(f"centroid z: mean change {mean:+.4f} over {len(both)} capsules "
                f"(steps {first.step} to {last.step}); {sum(d > 0 for d in dz)} moved downstream")
            if not mean > 0:
                fail(f"the capsules did not move downstream: mean Δz = {mean} "
                     f"between steps {first.step} and {last.step}")
        elif last.escapees == first.escapees:
            fail("no capsule present in both the first and the last sample, and no escapee")
    check_h5(samples, out_dir, log, strict_final)


def check_h5(samples: list, out_dir: str, log, strict_final: bool = False):
    try:
        import h5py
        import numpy as np
    except ImportError:
        log("h5py (or numpy) not importable: results.h5 comparison skipped")
        return
    path = os.path.join(out_dir, "results.h5")
    if not os.path.exists(path):
        fail(f"{path} does not exist")
    with h5py.File(path, "r") as f:
        if f.attrs.get("run_id") is not None:
            rid = f.attrs["run_id"]
            rid = rid.decode() if isinstance(rid, bytes) else str(rid)
            if rid != samples[0].run_id:
                fail(f"results.h5 run_id {rid}, the observables came from {samples[0].run_id}")
        n0 = samples[0].initial_capsules
        if n0 == 0 or "capsules/series/step" not in f:
            log("no capsule series in results.h5: payload comparison skipped")
            return
        h5steps = list(f["capsules/series/step"][:])
        common = [s for s in samples if not s.terminal and s.step in h5steps]
        if len(common) < 2:
            common = [s for s in samples if s.step in h5steps]
        if len(common) < 2:
            fail(f"fewer than two sampled steps in results.h5 /capsules/series/step "
                 f"(samples: {[s.step for s in samples]})")
        picked = [common[0], common[-1]]
        for s in picked:
            i = h5steps.index(s.step)
            if not same_bits(f["capsules/series/time"][i], s.time):
                fail(f"step {s.step}: time {s.time} vs results.h5 "
                     f"{f['capsules/series/time'][i]}")
            for name, (col, n) in watch.SERIES.items():
                data = np.asarray(f[f"capsules/series/{name}"][i], dtype="<f8")
                data = data.reshape(n0, n)
                for k in range(n0):
                    got = s.values[k * s.columns + col:k * s.columns + col + n]
                    want = data[k]
                    if any(not same_bits(g, w) for g, w in zip(got, want)):
                        fail(f"step {s.step}, capsule {k}, {name}: observables {list(got)} "
                             f"!= results.h5 /capsules/series/{name} {list(want)} "
                             f"(not bit-identical)")
        log(f"payload bit-identical to results.h5 /capsules/series at steps "
            f"{picked[0].step} and {picked[1].step}")
        final = samples[-1]
        if final.step in h5steps and final not in picked:
            i = h5steps.index(final.step)
            diff = [name for name, (col, n) in watch.SERIES.items()
                    if any(not same_bits(final.values[k * final.columns + col + j],
                                         np.asarray(f[f"capsules/series/{name}"][i],
                                                    dtype="<f8").reshape(n0, n)[k][j])
                           for k in range(n0) for j in range(n))]
            if diff:
                msg = (f"the final sample (step {final.step}, {final.phase_name}) differs from "
                       f"results.h5 at step {final.step} in {', '.join(diff)}: it repeats the "
                       f"values of the last sample (step {samples[-2].step})"
                       if len(samples) > 1 and final.values == samples[-2].values else
                       f"the final sample (step {final.step}) differs from results.h5 at that "
                       f"step in {', '.join(diff)}")
                if strict_final:
                    fail(msg)
                log("WARNING: " + msg)
            else:
                log(f"final sample (step {final.step}) bit-identical to results.h5 too")
        # Not promised by the doc: the header's figures against /clogging and /timeseries.
        notes = []
        for group, names in (("clogging", ("escapees", "present", "flow_throughs",
                                           "since_progress")),
                             ("timeseries", ("flow_rate", "mass", "max_speed"))):
            if f"{group}/step" not in f:
                continue
            gsteps = list(f[f"{group}/step"][:])
            for s in picked:
                if s.step not in gsteps:
                    continue
                j = gsteps.index(s.step)
                for name in names:
                    if name in f[group] and not same_bits(f[group][name][j], getattr(s, name)):
                        notes.append(f"{group}/{name} at step {s.step}: "
                                     f"{f[group][name][j]} vs header {getattr(s, name)}")
        if notes:
            log("note (not promised by the doc): " + "; ".join(notes))
        else:
            log("header figures equal results.h5 /clogging and /timeseries at those steps")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="check_watch.py", description=__doc__.split("\n\n")[0])
    p.add_argument("clogsim", help="path of the clogsim binary")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="passed on to clogsim run (repeatable)")
    p.add_argument("--out", help="output directory (default: a temporary one, removed)")
    p.add_argument("--keep", action="store_true", help="keep the temporary output directory")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds for the whole run")
    p.add_argument("--quiet", action="store_true", help="print only the verdict")
    p.add_argument("--strict-final", action="store_true",
                   help="fail (not only warn) when the final sample's payload differs from "
                        "results.h5 at its step")
    args = p.parse_args(argv)

    def log(msg):
        if not args.quiet:
            print(f"check_watch: {msg}", flush=True)

    if not os.path.exists(args.clogsim):
        print(f"check_watch: FAILED: {args.clogsim} does not exist", file=sys.stderr)
        return 2
    tmp = None
    out_dir = args.out
    if out_dir is None:
        tmp = tempfile.mkdtemp(prefix="check-watch-")
        out_dir = os.path.join(tmp, "out")
    log_path = os.path.join(tmp or os.path.dirname(os.path.abspath(out_dir)),
                            f"check-watch-{os.getpid()}.log")
    cmd = [args.clogsim, "run", args.scene, "--out", out_dir, "--quiet"]
    for s in args.set:
        cmd += ["--set", s]
    proc = None
    status = 1
    try:
        try:
            numbers = scene_numbers(args.scene, args.set)
        except (OSError, ValueError) as e:  # tomllib.TOMLDecodeError is a ValueError
            fail(f"cannot read the scene {args.scene}: {e}")
        watch.node()  # fails now, before starting anything, if iceoryx2 is missing
        log("running: " + " ".join(cmd))
        with open(log_path, "w") as logf:
            proc = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        run, samples = collect(proc, args.timeout, log)
        try:
            rc = proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            fail("clogsim did not exit within 120 s after its final sample")
        if rc != 0:
            fail(f"clogsim exited with status {rc}")
        verify(samples, numbers, out_dir, log, args.strict_final)
        print(f"check_watch: OK: run {run.run_id}, {len(samples)} samples, steps "
              f"{samples[0].step}..{samples[-1].step}, N = {samples[-1].escapees}/"
              f"{samples[-1].initial_capsules}, {samples[-1].clog_name}", flush=True)
        status = 0
    except CheckFailed as e:
        print(f"check_watch: FAILED: {e}", file=sys.stderr, flush=True)
    except watch.WatchError as e:
        print(f"check_watch: FAILED: {e}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("check_watch: interrupted", file=sys.stderr, flush=True)
    finally:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # clogsim stops its participants on Ctrl-C
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if status != 0 and os.path.exists(log_path):
            with open(log_path, errors="replace") as f:
                tail = f.read()[-3000:]
            if tail.strip():
                print(f"--- clogsim output ({log_path}), last lines:\n{tail}", file=sys.stderr)
        if tmp is not None and not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp is not None:
            log(f"kept {tmp}")
    return status


if __name__ == "__main__":
    sys.exit(main())
