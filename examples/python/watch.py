#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""watch.py: follow a running clogsim simulation from Python, through its live observables.

The coordinator of every run publishes `clogsim/<run id>/observables` (iceoryx2 0.10.0
publish-subscribe, history 1, safe overflow; user header `clogsim::ObservablesHeader`, payload a
slice of f64 with one row of 12 values per capsule), see docs/PROTOCOL.md, "Observables, and
finding runs". This program only reads: it never slows the simulation down or changes it.

    watch.py                  list the running simulations; follow the run if there is just one
    watch.py --list           only list them
    watch.py RUN              follow RUN (run id, unique prefix of one, or scene name)
    watch.py RUN --once       print the latest sample with its per-capsule table, then exit
    watch.py RUN --json       one JSON object per sample (strict JSON: NaN and infinity are null)
    watch.py RUN --plot N.png also draw N(t) (escapees against step) into N.png, refreshed every
                              few seconds and at the end (matplotlib, Agg backend)
    watch.py RUN --live       the same plot in a window (needs a display)

Exit status: 0 when the run finished or was interrupted (resumable), or when you stop watching
with Ctrl-C; 1 on any error: no run or several runs match, the run speaks another protocol
version, the run failed, or its coordinator disappeared without a final sample.

The functions are importable (`import watch`): find_runs, resolve_run, Watcher (open, latest,
follow), Observation (one decoded sample), format_line, format_table, NPlot.
Requires `pip install iceoryx2==0.10.0` (and matplotlib for --plot / --live).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import re
import struct
import sys
import time
from dataclasses import dataclass, field
from typing import Iterator, Optional

try:
    import iceoryx2 as iox2
except ImportError as _e:  # pragma: no cover - reported by main()
    iox2 = None
    _IMPORT_ERROR = _e
else:
    _IMPORT_ERROR = None

# ---------------------------------------------------------------------------------------------
# The contract (docs/PROTOCOL.md)

PROTOCOL_VERSION = 4
VERSION_ATTRIBUTE = "clogsim-protocol-version"
# The clock of the run's clog criterion, the unit of tau (flow_throughs, since_progress):
# "free-flow" or "flow". Only on the observables of runs with a clog criterion, and absent from
# runs of a clogsim before 2026-12-21: never require it.
CLOCK_ATTRIBUTE = "clogsim-clog-clock"
ICEORYX2_VERSION = "0.10.0"
MAGIC = 0x004D4953474F4C43  # "CLOGSIM\0" read as a little-endian u64
KIND_OBSERVABLES = 11
COLUMNS = 12  # values per capsule row in protocol version 4

SERVICE_RE = re.compile(r"^clogsim/([0-9a-f]{16})/observables$")
ANY_SERVICE_RE = re.compile(r"^clogsim/([0-9a-f]{16})/")

PHASES = {1: "starting", 2: "running", 3: "finished", 4: "interrupted", 5: "failed"}
TERMINAL_PHASES = (3, 4, 5)
CLOG_STATES = {0: "no capsules", 1: "undecided", 2: "evacuated", 3: "clogged"}

# The 12 payload columns, in order, and how they are grouped (names of results.h5
# /capsules/series/*, whose values the payload repeats bit for bit).
COLUMN_NAMES = ["x", "y", "z", "u_x", "u_y", "u_z", "D", "theta", "a", "b", "c", "dV/V0"]
SERIES = {  # results.h5 /capsules/series/<name>: (first column, number of columns)
    "centroid": (0, 3),
    "velocity": (3, 3),
    "taylor_deformation": (6, 1),
    "inclination": (7, 1),
    "semi_axes": (8, 3),
    "volume_drift": (11, 1),
}


class Header(ctypes.Structure):
    """`clogsim::Header` (32 B), the common header of every clogsim message."""

    _fields_ = [
        ("magic", ctypes.c_uint64),
        ("version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("run_id", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "clogsim::Header"


class ObservablesHeader(ctypes.Structure):
    """`clogsim::ObservablesHeader` (216 B), the user header of the observables service."""

    _fields_ = [
        ("header", Header),                       # @0, step = the step described
        ("time", ctypes.c_double),                # @32
        ("total_steps", ctypes.c_uint64),         # @40, the step limit
        ("pid", ctypes.c_uint32),                 # @48, of clogsim
        ("phase", ctypes.c_uint32),               # @52
        ("clog", ctypes.c_uint32),                # @56
        ("blocked", ctypes.c_uint32),             # @60
        ("initial_capsules", ctypes.c_uint32),    # @64, N0 = rows of the payload
        ("present", ctypes.c_uint32),             # @68
        ("escapees", ctypes.c_uint32),            # @72, N(t)
        ("columns", ctypes.c_uint32),             # @76
        ("flow_rate", ctypes.c_double),           # @80
        ("flow_throughs", ctypes.c_double),       # @88
        ("since_progress", ctypes.c_double),      # @96
        ("max_volume_drift", ctypes.c_double),    # @104
        ("min_gap", ctypes.c_double),             # @112
        ("mass", ctypes.c_double),                # @120
        ("max_speed", ctypes.c_double),           # @128
        ("steps_per_second", ctypes.c_double),    # @136
        ("wall_seconds", ctypes.c_double),        # @144
        ("scene", ctypes.c_uint8 * 64),           # @152
    ]

    @staticmethod
    def type_name() -> str:
        return "clogsim::ObservablesHeader"


assert ctypes.sizeof(Header) == 32 and ctypes.sizeof(ObservablesHeader) == 216


class WatchError(Exception):
    """An error with a message meant for the user."""


class RunEnded(WatchError):
    """The coordinator disappeared without publishing a final sample."""


class NoRunYet(WatchError):
    """wait_for_run: no run matching the predicate appeared in time."""


# ---------------------------------------------------------------------------------------------
# One decoded sample

HEADER_FIELDS = [
    "time", "total_steps", "pid", "phase", "clog", "blocked", "initial_capsules", "present",
    "escapees", "columns", "flow_rate", "flow_throughs", "since_progress", "max_volume_drift",
    "min_gap", "mass", "max_speed", "steps_per_second", "wall_seconds",
]


@dataclass
class Observation:
    """A copy of one observables sample (the shared-memory sample is released at once)."""

    run_id: str
    step: int
    time: float
    total_steps: int
    pid: int
    phase: int
    clog: int
    blocked: int
    initial_capsules: int
    present: int
    escapees: int
    columns: int
    flow_rate: float
    flow_throughs: float
    since_progress: float
    max_volume_drift: float
    min_gap: float
    mass: float
    max_speed: float
    steps_per_second: float
    wall_seconds: float
    scene: str
    values: tuple = field(repr=False, default=())  # initial_capsules x columns f64, row-major
    received: float = 0.0  # time.monotonic() when it was read

    @property
    def phase_name(self) -> str:
        return PHASES.get(self.phase, f"phase {self.phase}")

    @property
    def clog_name(self) -> str:
        return CLOG_STATES.get(self.clog, f"clog {self.clog}")

    @property
    def terminal(self) -> bool:
        return self.phase in TERMINAL_PHASES

    def row(self, k: int) -> Optional[tuple]:
        """Row k (original capsule index), or None if the capsule is gone (all NaN)."""
        r = self.values[k * self.columns:(k + 1) * self.columns]
        return None if all(math.isnan(v) for v in r) else r

    def rows(self) -> list:
        return [self.row(k) for k in range(self.initial_capsules)]

    def series(self, name: str, k: int):
        """Capsule k's value(s) of a results.h5 /capsules/series name (tuple, or float)."""
        first, n = SERIES[name]
        r = self.values[k * self.columns + first:k * self.columns + first + n]
        return r[0] if n == 1 else tuple(r)

    def to_json(self) -> dict:
        """The sample as a JSON-ready dict: fields named as in the doc; NaN/inf become None."""
        d = {"run_id": self.run_id, "step": self.step}
        for name in HEADER_FIELDS:
            d[name] = _finite(getattr(self, name))
        d["scene"] = self.scene
        d["phase_name"] = self.phase_name
        d["clog_name"] = self.clog_name
        caps = []
        for k in range(self.initial_capsules):
            if self.row(k) is None:
                caps.append(None)
                continue
            c = {"index": k}
            for name in SERIES:
                v = self.series(name, k)
                c[name] = [_finite(x) for x in v] if isinstance(v, tuple) else _finite(v)
            caps.append(c)
        d["capsules"] = caps
        return d


def _finite(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _decode(sample, run_id: str) -> Observation:
    """Copies and checks one received sample (see "What a receiver checks")."""
    raw = ctypes.string_at(sample.user_header_ptr, ctypes.sizeof(ObservablesHeader))
    h = ObservablesHeader.from_buffer_copy(raw)
    hd = h.header
    where = f"observables of run {run_id}, step {hd.step}"
    if hd.magic != MAGIC:
        raise WatchError(f"{where}: bad magic {hd.magic:#018x}, expected {MAGIC:#018x}")
    if hd.version != PROTOCOL_VERSION:
        raise WatchError(f"{where}: protocol version {hd.version} received, "
                         f"version {PROTOCOL_VERSION} expected")
    if hd.kind != KIND_OBSERVABLES:
        raise WatchError(f"{where}: message kind {hd.kind} received, {KIND_OBSERVABLES} expected")
    if f"{hd.run_id:016x}" != run_id:
        raise WatchError(f"{where}: run id {hd.run_id:016x} in the header")
    if h.columns < COLUMNS:
        raise WatchError(f"{where}: {h.columns} columns per row, at least {COLUMNS} expected")
    expected = h.initial_capsules * h.columns
    # iceoryx2 0.10 Python: payload().len() counts bytes; the sample header counts elements.
    count = sample.header.number_of_elements
    if count != expected:
        raise WatchError(f"{where}: payload of {count} values, expected initial_capsules "
                         f"{h.initial_capsules} x columns {h.columns} = {expected}")
    values = struct.unpack(f"<{count}d", ctypes.string_at(sample.payload_ptr, 8 * count))
    scene = bytes(h.scene).split(b"\0", 1)[0].decode("utf-8", "replace")
    return Observation(
        run_id=run_id, step=hd.step, scene=scene, values=values, received=time.monotonic(),
        **{name: getattr(h, name) for name in HEADER_FIELDS})


# ---------------------------------------------------------------------------------------------
# Finding runs

_NODE = None
_CONFIG = None


def _require_iceoryx2():
    if iox2 is None:
        raise WatchError(f"the iceoryx2 Python package is missing ({_IMPORT_ERROR}); "
                         f"install it with: pip install iceoryx2=={ICEORYX2_VERSION}")


def config():
    """The iceoryx2 default config (the one clogsim uses)."""
    global _CONFIG
    _require_iceoryx2()
    if _CONFIG is None:
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        _CONFIG = iox2.config.default()
    return _CONFIG


def node():
    """This process's iceoryx2 node (created on first use)."""
    global _NODE
    if _NODE is None:
        cfg = config()
        try:
            _NODE = (iox2.NodeBuilder.new().name(iox2.NodeName.new("clogsim-watch-py"))
                     .config(cfg).create(iox2.ServiceType.Ipc))
        except Exception as e:  # iox2.NodeCreationFailure
            raise WatchError(f"cannot create an iceoryx2 node: {e!r}") from e
    return _NODE


def pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, belongs to someone else
    return True


@dataclass
class RunInfo:
    run_id: str
    version: Optional[str]  # clogsim-protocol-version attribute of its services
    has_observables: bool
    latest: Optional[Observation] = None
    node_pids: tuple = ()  # pids of the iceoryx2 nodes attached to the observables service
    error: Optional[str] = None
    clock: Optional[str] = None  # clogsim-clog-clock attribute: the unit of tau, if known

    @property
    def pid(self) -> Optional[int]:
        return self.latest.pid if self.latest is not None else None

    @property
    def alive(self) -> bool:
        if self.latest is not None:
            return pid_alive(self.latest.pid)
        return any(pid_alive(p) for p in self.node_pids)

    @property
    def scene(self) -> str:
        return self.latest.scene if self.latest is not None else "?"


def _attribute(details, key: str) -> Optional[str]:
    try:
        for kv in details.attributes().values:
            if kv.key.to_string() == key:
                return kv.value.to_string()
    except Exception:
        pass
    return None


def _node_pids(details) -> tuple:
    pids = []
    try:
        for state in details.nodes():
            view = getattr(state, "_0", None)
            det = getattr(view, "details", None) if view is not None else None
            if det is not None and type(state).__name__ == "Alive":
                pids.append(int(det.process_id))
    except Exception:
        pass
    return tuple(pids)


def scan_services() -> dict:
    """All clogsim runs that have services on this machine: run id -> RunInfo (no samples yet).

    Only lists iceoryx2's services; opens nothing."""
    try:
        services = iox2.Service.list(config(), iox2.ServiceType.Ipc)
    except Exception as e:
        raise WatchError(f"cannot list the iceoryx2 services: {e!r}") from e
    runs: dict = {}
    for details in services:
        try:
            name = details.name().to_string()
        except Exception:
            continue
        m = ANY_SERVICE_RE.match(name)
        if not m:
            continue
        run = runs.setdefault(m.group(1), RunInfo(m.group(1), None, False))
        if run.version is None:
            run.version = _attribute(details, VERSION_ATTRIBUTE)
        if SERVICE_RE.match(name):
            run.has_observables = True
            run.version = _attribute(details, VERSION_ATTRIBUTE)
            run.clock = _attribute(details, CLOCK_ATTRIBUTE)
            run.node_pids = _node_pids(details)
    return runs


def find_runs(wait: float = 1.0, include_ended: bool = False) -> list:
    """The clogsim runs with an observables service, each with its latest sample.

    Waits up to `wait` seconds for the latest samples (the coordinator hands its last sample
    to a new subscriber within about 100 ms). Runs whose coordinator pid is gone are left out
    unless include_ended. Runs of another protocol version are kept, with `error` set."""
    runs = [r for r in scan_services().values() if r.has_observables]
    watchers = {}
    for r in runs:
        try:
            watchers[r.run_id] = Watcher(r.run_id, version_hint=r.version)
        except WatchError as e:
            r.error = str(e)
    deadline = time.monotonic() + wait
    pending = set(watchers)
    while pending and time.monotonic() < deadline:
        for run_id in list(pending):
            try:
                obs = watchers[run_id].receive_all()
            except WatchError as e:
                next(r for r in runs if r.run_id == run_id).error = str(e)
                pending.discard(run_id)
                continue
            if obs:
                next(r for r in runs if r.run_id == run_id).latest = obs[-1]
                pending.discard(run_id)
        if pending:
            time.sleep(0.02)
    for w in watchers.values():
        w.close()
    if not include_ended:
        runs = [r for r in runs if r.error is not None or r.alive]
    runs.sort(key=lambda r: (r.scene, r.run_id))
    return runs


def resolve_run(query: str, runs: list) -> RunInfo:
    """The one run that `query` names: its run id, a unique prefix of it, or its scene name."""
    q = query.strip().lower()
    exact = [r for r in runs if r.run_id == q]
    if exact:
        return exact[0]
    by_id = [r for r in runs if r.run_id.startswith(q)] if re.fullmatch(r"[0-9a-f]+", q) else []
    by_scene = [r for r in runs if r.latest is not None and r.latest.scene == query.strip()]
    matches = {r.run_id: r for r in by_id + by_scene}
    if len(matches) == 1:
        return next(iter(matches.values()))
    if not matches:
        # A run of an older protocol has services but no observables service.
        others = [r for r in scan_services().values()
                  if not r.has_observables and r.run_id.startswith(q)]
        if len(others) == 1 and others[0].version not in (None, str(PROTOCOL_VERSION)):
            raise WatchError(f"run {others[0].run_id} speaks protocol version "
                             f"{others[0].version}, this watcher speaks {PROTOCOL_VERSION} "
                             f"(observables exist from version 4 on)")
        if len(others) == 1:
            raise WatchError(f"run {others[0].run_id} has no observables service "
                             f"(yet): is it starting, or has it ended?")
        live = ", ".join(f"{r.run_id} ({r.scene})" for r in runs) or "none"
        hint = (": it has ended (a run that ended cleanly leaves no services; see its "
                "results.h5), or it never ran here" if re.fullmatch(r"[0-9a-f]{16}", q) else "")
        raise WatchError(f"no running clogsim simulation matches {query!r}{hint} "
                         f"(running: {live})")
    listing = ", ".join(f"{r.run_id} ({r.scene})" for r in matches.values())
    raise WatchError(f"{query!r} matches several runs: {listing}; give more of the run id")


def wait_for_run(predicate, timeout: float, poll: float = 0.25) -> RunInfo:
    """Polls find_runs() until a run satisfies predicate(RunInfo) (e.g. a given pid)."""
    deadline = time.monotonic() + timeout
    while True:
        for r in find_runs(wait=0.5):
            if r.error is None and r.latest is not None and predicate(r):
                return r
        if time.monotonic() >= deadline:
            raise NoRunYet(f"no matching clogsim run appeared within {timeout:.0f} s")
        time.sleep(poll)


# ---------------------------------------------------------------------------------------------
# Following one run

class Watcher:
    """A subscriber to one run's observables. Only reads; samples are released at once."""

    def __init__(self, run_id: str, version_hint: Optional[str] = None):
        self.run_id = run_id
        self.name = f"clogsim/{run_id}/observables"
        verifier = iox2.AttributeVerifier.new().require(
            iox2.AttributeKey.new(VERSION_ATTRIBUTE),
            iox2.AttributeValue.new(str(PROTOCOL_VERSION)))
        n = node()
        try:
            self.service = (n.service_builder(iox2.ServiceName.new(self.name))
                            .publish_subscribe(iox2.Slice[ctypes.c_double])
                            .user_header(ObservablesHeader)
                            .open_with_attributes(verifier))
        except Exception as e:  # iox2.PublishSubscribeOpenError
            text = repr(e)
            if "IncompatibleAttributes" in text or (
                    version_hint is not None and version_hint != str(PROTOCOL_VERSION)):
                version = version_hint
                if version is None:
                    info = scan_services().get(run_id)
                    version = info.version if info else None
                raise WatchError(f"run {run_id} speaks protocol version {version or '?'}, "
                                 f"this watcher speaks {PROTOCOL_VERSION} "
                                 f"(iceoryx2: {_short(e)})") from e
            if "DoesNotExist" in text:
                raise WatchError(f"run {run_id} has no observables service (any more): "
                                 f"it has ended") from e
            raise WatchError(f"cannot open {self.name} (iceoryx2: {_short(e)})") from e
        try:
            self.subscriber = self.service.subscriber_builder().create()
        except Exception as e:  # iox2.SubscriberCreateError, e.g. 16 subscribers already
            raise WatchError(f"cannot subscribe to {self.name} (iceoryx2: {_short(e)}; "
                             f"at most 16 observers per run)") from e
        self.last: Optional[Observation] = None

    def receive_all(self) -> list:
        """Every sample waiting in the buffer, oldest first (possibly none)."""
        out = []
        while True:
            try:
                sample = self.subscriber.receive()
            except Exception as e:  # iox2.ReceiveError
                raise WatchError(f"receiving from {self.name}: {e!r}") from e
            if sample is None:
                break
            try:
                obs = _decode(sample, self.run_id)
            finally:
                sample.delete()  # give the sample back to the publisher at once
            out.append(obs)
        if out:
            self.last = out[-1]
        return out

    def latest(self, timeout: float = 5.0) -> Observation:
        """The current state of the run (waits up to timeout for the first sample)."""
        deadline = time.monotonic() + timeout
        while True:
            obs = self.receive_all()
            if obs:
                return obs[-1]
            if self.last is not None:
                return self.last
            if time.monotonic() >= deadline:
                raise WatchError(f"no sample from run {self.run_id} within {timeout:.1f} s: "
                                 f"its coordinator may have ended")
            _wait(0.05)

    def follow(self, first_timeout: float = 5.0, poll: float = 0.1,
               pid_check: float = 1.0) -> Iterator[Observation]:
        """Yields every sample from the current one on, until a final phase (finished,
        interrupted, failed), which is yielded last. Raises RunEnded if the coordinator's
        pid disappears first (after reading what it published before)."""
        first = self.latest(first_timeout)
        yield first
        if first.terminal:
            return
        pid = first.pid
        next_check = time.monotonic() + pid_check
        while True:
            _wait(poll)
            for obs in self.receive_all():
                yield obs
                if obs.terminal:
                    return
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + pid_check
                if not pid_alive(pid):
                    for obs in self.receive_all():  # anything published before it ended
                        yield obs
                        if obs.terminal:
                            return
                    last = self.last
                    raise RunEnded(f"run {self.run_id}: the coordinator (pid {pid}) is gone "
                                   f"without a final sample (last: step {last.step}, "
                                   f"{last.phase_name})")

    def close(self):
        for attr in ("subscriber", "service"):
            obj = getattr(self, attr, None)
            if obj is not None and hasattr(obj, "delete"):
                try:
                    obj.delete()
                except Exception:
                    pass
            setattr(self, attr, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _short(e: Exception) -> str:
    """iceoryx2's error name, e.g. IncompatibleAttributes, from PublishSubscribeOpenError(...)."""
    return ", ".join(str(a) for a in e.args) or type(e).__name__


def _wait(seconds: float):
    """Sleeps between polls. A plain sleep, so that Python's signal handlers (Ctrl-C, and the
    SIGTERM handler main() installs) run at once; iceoryx2's node.wait would turn them into
    NodeWaitFailure only while it waits, and a signal arriving between waits would be lost."""
    time.sleep(seconds)


def install_signal_handlers():
    """Ctrl-C and SIGTERM raise KeyboardInterrupt (call after the iceoryx2 node exists, so that
    these handlers are the ones in place)."""
    import signal

    def _stop(signum, _frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)


# ---------------------------------------------------------------------------------------------
# Text output

def _num(v: float, fmt: str = ".3g", none: str = "–") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return none
    if isinstance(v, float) and math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return format(v, fmt)


def _duration(seconds: float) -> str:
    if seconds is None or not math.isfinite(seconds) or seconds < 0:
        return "–"
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}"


def eta_seconds(obs: Observation) -> float:
    sps = obs.steps_per_second
    if not (isinstance(sps, float) and math.isfinite(sps) and sps > 0):
        return math.nan
    return max(0, obs.total_steps - obs.step) / sps


def format_line(obs: Observation, clock: Optional[str] = None) -> str:
    """One line per sample: step, speed, ETA, phase, clog state, N(t)/N0, tau (with the clock
    it is counted on, RunInfo.clock, if known), drift, gap, Q."""
    width = len(str(obs.total_steps))
    pct = 100.0 * obs.step / obs.total_steps if obs.total_steps else math.nan
    state = obs.clog_name + (" BLOCKED" if obs.blocked else "")
    eta = "–" if obs.terminal else _duration(eta_seconds(obs))
    return (f"step {obs.step:>{width}}/{obs.total_steps} ({_num(pct, '5.1f')}%)"
            f"  {_num(obs.steps_per_second, '7.1f'):>7} steps/s  ETA {eta:>8}"
            f"  {obs.phase_name:<11} {state:<10}"
            f"  N {obs.escapees}/{obs.initial_capsules}"
            f"  τ {_num(obs.flow_throughs, '.3f')}{' ' + clock if clock else ''}"
            f"  |ΔV|/V0 {_num(obs.max_volume_drift, '.2e')}"
            f"  gap {_num(obs.min_gap, '.3f')}"
            f"  Q {_num(obs.flow_rate, '.4g')}")


def format_table(obs: Observation) -> str:
    """The per-capsule table of a sample (capsules with values, i.e. not NaN)."""
    lines = [f"{'k':>3} {'x':>9} {'y':>9} {'z':>9} {'u_z':>10} {'D':>8} {'ΔV/V0':>10}"]
    missing = 0
    for k in range(obs.initial_capsules):
        r = obs.row(k)
        if r is None:
            missing += 1
            continue
        lines.append(f"{k:>3} {_num(r[0], '9.3f')} {_num(r[1], '9.3f')} {_num(r[2], '9.3f')} "
                     f"{_num(r[5], '10.3e')} {_num(r[6], '8.4f')} {_num(r[11], '10.2e')}")
    removed = obs.initial_capsules - obs.present
    if removed > 0:
        lines.append(f"({removed} of {obs.initial_capsules} capsules removed at the outlet)")
    if missing > removed:  # e.g. the first sample (phase starting): nothing measured yet
        lines.append(f"({missing - removed} capsules without values yet)")
    return "\n".join(lines)


def format_summary(obs: Observation) -> str:
    return (f"run {obs.run_id}  scene {obs.scene}  pid {obs.pid}  N0 = {obs.initial_capsules}"
            f"  present {obs.present}  wall {_duration(obs.wall_seconds)}"
            f"  mass {_num(obs.mass, '.6g')}  max |u| {_num(obs.max_speed, '.3g')}"
            f"  since progress {_num(obs.since_progress, '.3f')} τ")


def format_run_list(runs: list) -> str:
    head = (f"{'RUN':<16}  {'SCENE':<16} {'STEP':>21}  {'PHASE':<11} {'CLOG':<10} "
            f"{'N/N0':>7} {'PID':>7}")
    lines = [head]
    for r in runs:
        o = r.latest
        if r.error is not None:
            lines.append(f"{r.run_id:<16}  ({r.error})")
        elif o is None:
            lines.append(f"{r.run_id:<16}  {'?':<16} {'(no sample yet)':>21}  "
                         f"{'':<11} {'':<10} {'':>7} "
                         f"{','.join(map(str, r.node_pids)) or '?':>7}")
        else:
            lines.append(f"{r.run_id:<16}  {o.scene:<16} {f'{o.step}/{o.total_steps}':>21}  "
                         f"{o.phase_name:<11} {o.clog_name:<10} "
                         f"{f'{o.escapees}/{o.initial_capsules}':>7} {o.pid:>7}")
    return "\n".join(lines)


def json_line(obs: Observation) -> str:
    return json.dumps(obs.to_json(), allow_nan=False, ensure_ascii=False)


# ---------------------------------------------------------------------------------------------
# N(t) plot

class NPlot:
    """Collects N(t) (escapees against step) and draws it into a PNG or a window."""

    def __init__(self, path: Optional[str] = None, live: bool = False, every: float = 5.0):
        self.path, self.live, self.every = path, live, every
        self.steps: list = []
        self.escapees: list = []
        self.last: Optional[Observation] = None
        self._next = 0.0
        import matplotlib
        if not live:
            matplotlib.use("Agg")
        elif not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                  or sys.platform in ("darwin", "win32")):
            raise WatchError("--live needs a display ($DISPLAY is not set); "
                             "use --plot FILE.png instead")
        import matplotlib.pyplot as plt
        self.plt = plt
        self.fig, self.ax = plt.subplots(figsize=(7, 4), dpi=100)
        if live:
            plt.ion()
            plt.show(block=False)

    def add(self, obs: Observation):
        if self.steps and obs.step == self.steps[-1]:
            self.escapees[-1] = obs.escapees  # the final sample repeats the last step
        else:
            self.steps.append(obs.step)
            self.escapees.append(obs.escapees)
        self.last = obs
        if time.monotonic() >= self._next:
            self.draw()

    def draw(self):
        self._next = time.monotonic() + self.every
        o = self.last
        if o is None:
            return
        ax = self.ax
        ax.clear()
        ax.step(self.steps, self.escapees, where="post", color="tab:blue", label="N(t)")
        ax.axhline(o.initial_capsules, color="gray", ls="--", lw=0.8,
                   label=f"N0 = {o.initial_capsules}")
        ax.set_xlim(0, max(o.total_steps, self.steps[-1], 1))
        ax.set_ylim(-0.3, o.initial_capsules + 0.5)
        ax.set_xlabel("step")
        ax.set_ylabel("escapees N(t)")
        joined = f" (followed from step {self.steps[0]})" if self.steps[0] > 0 else ""
        ax.set_title(f"{o.scene}, run {o.run_id}: {o.phase_name}, {o.clog_name}, "
                     f"step {o.step}{joined}", fontsize=9)
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(alpha=0.3)
        self.fig.tight_layout()
        if self.path:
            tmp = f"{self.path}.tmp-{os.getpid()}"
            self.fig.savefig(tmp, format="png")
            os.replace(tmp, self.path)  # readers never see a half-written file
        if self.live:
            self.plt.pause(0.001)

    def close(self):
        self.draw()
        self.plt.close(self.fig)


# ---------------------------------------------------------------------------------------------
# Command line

def _print(line: str = "", file=None):
    print(line, file=file or sys.stdout, flush=True)


def _err(msg: str):
    print(f"watch.py: {msg}", file=sys.stderr, flush=True)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="watch.py",
        description="Follow a running clogsim simulation through its live observables "
                    "(iceoryx2, read-only). Without RUN: list the running simulations, and "
                    "follow the run if there is only one.")
    p.add_argument("run", nargs="?", metavar="RUN",
                   help="run id, unique prefix of one, or scene name (as `clogsim ps` shows)")
    p.add_argument("--list", action="store_true", help="only list the running simulations")
    p.add_argument("--once", action="store_true",
                   help="print the latest sample with its per-capsule table and exit")
    p.add_argument("--json", action="store_true",
                   help="print samples (or, with --list, runs) as JSON lines")
    p.add_argument("--plot", metavar="FILE.png", help="draw N(t) into this PNG")
    p.add_argument("--plot-every", type=float, default=5.0, metavar="S",
                   help="seconds between PNG updates while running (default 5)")
    p.add_argument("--live", action="store_true", help="show N(t) in a window (needs a display)")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="seconds to wait for a run's first sample (default 5)")
    return p.parse_args(argv)


def _list(runs: list, as_json: bool):
    if as_json:
        for r in runs:
            d = {"run_id": r.run_id, "protocol_version": r.version, "clog_clock": r.clock,
                 "error": r.error,
                 "sample": None if r.latest is None else
                 {k: v for k, v in r.latest.to_json().items() if k != "capsules"}}
            _print(json.dumps(d, allow_nan=False, ensure_ascii=False))
    else:
        _print(format_run_list(runs))


def run_follow(run_id: str, args, clock: Optional[str] = None) -> int:
    plot = NPlot(args.plot, args.live, args.plot_every) if (args.plot or args.live) else None
    watcher = Watcher(run_id)
    last = None
    try:
        if args.once:
            last = watcher.latest(args.wait)
            if plot:
                plot.add(last)
            if args.json:
                _print(json_line(last))
            else:
                _print(format_summary(last))
                _print(format_line(last, clock))
                _print(format_table(last))
            return 0
        first = True
        for obs in watcher.follow(first_timeout=args.wait):
            last = obs
            if first and not args.json:
                _print(f"following run {obs.run_id} (scene {obs.scene}, coordinator pid "
                       f"{obs.pid}, {obs.total_steps} steps, N0 = {obs.initial_capsules}); "
                       f"Ctrl-C stops watching, not the run")
            first = False
            _print(json_line(obs) if args.json else format_line(obs, clock))
            if plot:
                plot.add(obs)
        msg = f"run {last.run_id} {last.phase_name} at step {last.step}: {last.clog_name}, " \
              f"N = {last.escapees}/{last.initial_capsules}"
        if last.phase == 4:
            msg += " (clogsim resume continues it)"
        _print(msg, file=sys.stderr if args.json else sys.stdout)
        return 1 if last.phase == 5 else 0
    except KeyboardInterrupt:
        _print("", file=sys.stderr)
        _err(f"stopped watching run {run_id}"
             + (f" at step {last.step}" if last else "") + "; the simulation goes on")
        return 0
    finally:
        watcher.close()
        if plot:
            try:
                plot.close()
                if args.plot:
                    _err(f"wrote {args.plot}")
            except Exception as e:  # never lose the exit status to the plot
                _err(f"could not write the plot: {e}")


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        _require_iceoryx2()
        node()
        install_signal_handlers()
        every = find_runs(wait=min(args.wait, 2.0), include_ended=True)
        runs = [r for r in every if r.error is not None or r.alive]
        ended = len(every) - len(runs)
        if args.run is None or args.list:
            if ended and not args.json:
                _err(f"skipped {ended} ended run(s) whose services linger")
            if not runs:
                if args.list:
                    _err("no clogsim simulation is running on this machine")
                    return 0
                raise WatchError("no clogsim simulation is running on this machine")
            if args.list or len(runs) > 1:
                _list(runs, args.json)
                if args.list:
                    return 0
                raise WatchError(f"{len(runs)} simulations are running: name one "
                                 f"(run id, unique prefix of one, or scene name)")
            run = runs[0]
            if run.error is not None:
                raise WatchError(run.error)
            if not args.json and not args.once:
                _print(format_run_list(runs))
        else:
            try:
                run = resolve_run(args.run, runs)
            except WatchError as e:
                try:
                    gone = resolve_run(args.run, every) if ended else None
                except WatchError:
                    gone = None
                if gone is None or gone.error is not None:
                    raise e from None
                who = f"its coordinator (pid {gone.pid}) is gone" if gone.pid else \
                    "no live process holds its services"
                raise WatchError(f"run {gone.run_id} (scene {gone.scene}) has ended: "
                                 f"{who}") from None
            if run.error is not None:
                raise WatchError(run.error)
        return run_follow(run.run_id, args, run.clock)
    except WatchError as e:  # includes RunEnded
        _err(str(e))
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 0
    except BrokenPipeError:  # e.g. watch.py --json | head
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
