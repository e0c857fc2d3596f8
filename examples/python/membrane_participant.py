#!/usr/bin/env python3
"""A clogsim membrane participant in Python: a spring-network capsule model.

Written from docs/PROTOCOL.md (protocol version 4) and the iceoryx2 Python package alone, as a
proof that the written contract is enough to replace `membrane-proc`. The coordinator starts it
when CLOGSIM_MEMBRANE_PROC points at this file:

    membrane_participant.py --run-id HEX16 --threads N --coordinator-pid PID

Model (see examples/python/README.md): every capsule is an icosphere of radius
`capsules.radius` subdivided `capsules.mesh_level` times; linear springs on the mesh edges
(rest length = initial length, stiffness k = 4 κ_s / √3, the spring constant of a triangular
net whose 2D shear modulus is κ_s) plus a volume penalty E_v = κ_v (V − V₀)² / (2 V₀). The
nodes move with the fluid velocity the fluid interpolates: X(t+1) = X(t) + u(t).
"""

import argparse
import ctypes
import math
import os
import signal
import struct
import sys
import time
import zlib
from importlib.metadata import PackageNotFoundError, version as package_version

try:
    import tomllib  # Python ≥ 3.11
except ModuleNotFoundError:  # pragma: no cover - older Pythons with tomli installed
    import tomli as tomllib  # type: ignore[no-redef]

import numpy as np
import iceoryx2 as iox2

NAME = "membrane_participant.py"
VERSION = "0.1.0"
# The protocol versions this participant speaks, preferred first. Version 4 differs from 3, for
# a membrane, only in the version number (headers and the service attribute) and in the
# structured `hello` message, which this participant sends in the version-4 form either way.
PROTOCOL_VERSIONS = (4,)
MAGIC = 0x004D4953474F4C43  # "CLOGSIM\0" read as a little-endian u64

# Header kinds.
K_SCENE, K_COMMAND, K_FLUID_STATUS, K_FIELDS = 1, 2, 3, 4
K_NODES, K_VELOCITIES, K_MEMBRANE_STATUS, K_SNAPSHOT, K_TOPOLOGY, K_ROSTER = 5, 6, 7, 8, 9, 10
# Command actions and flags.
A_ADVANCE, A_STOP, A_CHECKPOINT, A_RESTORE = 1, 2, 3, 4
FLAG_CAPSULE_SNAPSHOT = 1 << 1
# Status states.
S_HELLO, S_READY, S_RUNNING, S_ADVANCED, S_STOPPED, S_FAILED = 1, 2, 3, 4, 5, 6

EVENT_ID = 1
HEARTBEAT_S = 0.5  # the doc asks for at least one status a second while computing or waiting
WAIT_SLICE_S = 0.25  # one blocking wait on a wake event; pid and heartbeat checks in between
VOLUME_DRIFT_LIMIT = 0.5

u32, u64, f64 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_double


# --- message layouts (docs/PROTOCOL.md, "Layouts") -------------------------------------------


class Header(ctypes.Structure):
    _fields_ = [("magic", u64), ("version", u32), ("kind", u32), ("run_id", u64), ("step", u64)]

    @staticmethod
    def type_name():
        return "clogsim::Header"


class Command(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("action", u32),
        ("flags", u32),
        ("target_step", u64),
        ("sequence", u64),
    ]

    @staticmethod
    def type_name():
        return "clogsim::Command"


class MembraneStatus(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("state", u32),
        ("threads", u32),
        ("sequence", u64),
        ("capsules", u32),
        ("nodes_per_capsule", u32),
        ("max_volume_drift", f64),
        ("max_area_drift", f64),
        ("min_gap", f64),
        ("max_displacement", f64),
        ("compute_seconds", f64),
        ("wait_seconds", f64),
        ("message", ctypes.c_ubyte * 256),
    ]

    @staticmethod
    def type_name():
        return "clogsim::MembraneStatus"


class Vec3(ctypes.Structure):
    _fields_ = [("x", f64), ("y", f64), ("z", f64)]

    @staticmethod
    def type_name():
        return "clogsim::Vec3"


class NodeHeader(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("nodes", u32),
        ("capsules", u32),
        ("nodes_per_capsule", u32),
        ("arrays", u32),
    ]

    @staticmethod
    def type_name():
        return "clogsim::NodeHeader"


class TopologyHeader(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("nodes_per_capsule", u32),
        ("triangles", u32),
        ("capsules", u32),
        ("reserved", u32),
        ("reference_volume", f64),
        ("reference_area", f64),
    ]

    @staticmethod
    def type_name():
        return "clogsim::TopologyHeader"


class RosterHeader(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("capsules", u32),
        ("initial_capsules", u32),
        ("removed_total", u32),
        ("reserved", u32),
    ]

    @staticmethod
    def type_name():
        return "clogsim::RosterHeader"


for _t, _size in [
    (Header, 32),
    (Command, 56),
    (MembraneStatus, 360),
    (Vec3, 24),
    (NodeHeader, 48),
    (TopologyHeader, 64),
    (RosterHeader, 48),
]:
    assert ctypes.sizeof(_t) == _size, (_t.__name__, ctypes.sizeof(_t))
assert MembraneStatus.message.offset == 104 and Command.target_step.offset == 40


class Failure(Exception):
    """An error that ends the run: answered with status `failed` and a non-zero exit."""


class StopRequested(Exception):
    """A `stop` command (possibly received while waiting for the fluid)."""

    def __init__(self, sequence):
        super().__init__("stop")
        self.sequence = sequence


class CoordinatorGone(Exception):
    pass


def log(msg):
    print(f"{NAME}: {msg}", file=sys.stderr, flush=True)


# --- mesh ------------------------------------------------------------------------------------


def icosphere(level, radius):
    """Nodes (n, 3) and counter-clockwise (seen from outside) triangles (T, 3) of an icosphere:
    the icosahedron, each triangle split in four `level` times, nodes projected on the sphere.
    Level 3: 642 nodes, 1280 triangles."""
    p = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array(
        [
            [-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0],
            [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
            [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1],
        ],
        dtype=float,
    )
    t = np.array(
        [
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
            [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
            [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
            [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ],
        dtype=np.int64,
    )
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(level):
        # Each edge once (sorted pair), its midpoint a new node.
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        e.sort(axis=1)
        uniq, inverse = np.unique(e, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        m = len(v) + inverse.reshape(3, -1)  # midpoints of edges 01, 12, 20 of every triangle
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        m01, m12, m20 = m[0], m[1], m[2]
        t = np.concatenate(
            [
                np.stack([a, m01, m20], 1),
                np.stack([b, m12, m01], 1),
                np.stack([c, m20, m12], 1),
                np.stack([m01, m12, m20], 1),
            ]
        )
        v = np.concatenate([v, mid])
    v *= radius
    # Orientation: counter-clockwise seen from outside ⇔ positive signed volume.
    x0, x1, x2 = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    if np.einsum("ij,ij->", x0, np.cross(x1, x2)) < 0:
        t = t[:, [0, 2, 1]]
    return v, t


def mesh_edges(tri):
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


class SpringCapsules:
    """M capsules of one mesh, positions X (M, n, 3); every operation vectorised over capsules."""

    def __init__(self, ref_nodes, tri, k_spring, k_volume):
        self.n = len(ref_nodes)
        self.tri = tri.astype(np.int64)
        self.edges = mesh_edges(self.tri)
        self.k = k_spring
        self.kv = k_volume
        d = ref_nodes[self.edges[:, 1]] - ref_nodes[self.edges[:, 0]]
        self.rest = np.linalg.norm(d, axis=1)
        v0, a0 = self.volume_area(ref_nodes[None])
        self.v0, self.a0 = float(v0[0]), float(a0[0])

    def _accumulate(self, m, index, values):
        """Σ over `index` (per capsule) of values (m, K, 3) → (m, n, 3)."""
        n = self.n
        flat = (np.arange(m)[:, None] * n + index[None, :]).ravel()
        out = np.empty((m * n, 3))
        vals = values.reshape(-1, 3)
        for k in range(3):
            out[:, k] = np.bincount(flat, weights=vals[:, k], minlength=m * n)
        return out.reshape(m, n, 3)

    def volume_area(self, x):
        c = x.mean(axis=1, keepdims=True)
        xc = x - c
        x0, x1, x2 = xc[:, self.tri[:, 0]], xc[:, self.tri[:, 1]], xc[:, self.tri[:, 2]]
        vol = np.einsum("mti,mti->m", x0, np.cross(x1, x2)) / 6.0
        area = 0.5 * np.linalg.norm(np.cross(x1 - x0, x2 - x0), axis=2).sum(axis=1)
        return vol, area

    def forces(self, x):
        """F = −∂E/∂X (m, n, 3) and the volumes and areas (m,)."""
        m = x.shape[0]
        if m == 0:
            return np.zeros((0, self.n, 3)), np.zeros(0), np.zeros(0)
        i, j = self.edges[:, 0], self.edges[:, 1]
        d = x[:, j] - x[:, i]
        length = np.linalg.norm(d, axis=2)
        f = (self.k * (length - self.rest) / length)[..., None] * d  # on node i, towards j
        force = self._accumulate(m, i, f) - self._accumulate(m, j, f)
        # Volume penalty, distributed by the volume gradient ∂V/∂X.
        c = x.mean(axis=1, keepdims=True)
        xc = x - c
        x0, x1, x2 = xc[:, self.tri[:, 0]], xc[:, self.tri[:, 1]], xc[:, self.tri[:, 2]]
        g = np.concatenate([np.cross(x1, x2), np.cross(x2, x0), np.cross(x0, x1)], axis=1) / 6.0
        grad = self._accumulate(m, self.tri.T.reshape(-1), g)
        vol = np.einsum("mti,mti->m", x0, np.cross(x1, x2)) / 6.0
        area = 0.5 * np.linalg.norm(np.cross(x1 - x0, x2 - x0), axis=2).sum(axis=1)
        force -= (self.kv * (vol - self.v0) / self.v0)[:, None, None] * grad
        return force, vol, area


# --- scene -----------------------------------------------------------------------------------


class Scene:
    def __init__(self, text):
        try:
            s = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise Failure(f"scene: not valid TOML: {e}") from e
        g = s.get("geometry", {})
        fl = s.get("fluid", {})
        caps = s.get("capsules")
        if caps is None:
            raise Failure("scene: no [capsules] section, nothing for a membrane participant")
        self.text = text
        self.W, self.H, self.L = int(g["width"]), int(g["height"]), int(g["length"])
        self.periodic = set(g.get("periodic", ["z"]))
        self.tau = float(fl.get("tau", 1.0))
        self.rho = float(fl.get("density", 1.0))
        self.body_force = [float(c) for c in fl.get("body_force", [0.0, 0.0, 0.0])]
        self.count = int(caps.get("count", 1))
        self.radius = float(caps["radius"])
        self.level = int(caps.get("mesh_level", 3))
        self.volume_modulus = float(caps.get("volume_modulus", 1.0))
        self.repulsion_range = float(caps.get("repulsion_range", 1.0))
        self.outlet = caps.get("outlet", "remove")
        if self.outlet not in ("remove", "periodic"):
            raise Failure(f"scene: capsules.outlet = {self.outlet!r}: expected \"remove\" or \"periodic\"")
        self.outlet_z = float(caps.get("outlet_z", self.L - 2.0 * self.radius))
        nu = (self.tau - 0.5) / 3.0
        self.nu = nu
        self.shear_rate = self.nominal_shear_rate(g)
        if "shear_modulus" in caps:
            self.shear_modulus = float(caps["shear_modulus"])
        elif "capillary_number" in caps:
            ca = float(caps["capillary_number"])
            if not (ca > 0.0 and self.shear_rate > 0.0):
                raise Failure(
                    f"scene: capsules.capillary_number = {ca} needs a positive nominal shear rate "
                    f"(γ̇ = {self.shear_rate}); give capsules.shear_modulus instead"
                )
            self.shear_modulus = self.rho * nu * self.radius * self.shear_rate / ca
        else:
            raise Failure("scene: capsules: neither shear_modulus nor capillary_number")
        friction = caps.get("friction")
        if friction is not None and float(friction.get("coefficient", 0.0)) > 0.0:
            raise Failure(
                "scene: capsules.friction: contact friction is not implemented by this "
                "participant (its capsules have no repulsion contacts); drop [capsules.friction] "
                "or use membrane-proc"
            )
        placement = caps.get("placement", {})
        if "centres" not in placement:
            unsupported = [k for k in ("region_z", "seed") if k in placement] or ["(none)"]
            raise Failure(
                "scene: capsules.placement: only explicit `centres` are supported by this "
                f"participant, the scene uses {', '.join(unsupported)}"
            )
        centres = np.asarray(placement["centres"], dtype=float).reshape(-1, 3)
        if len(centres) != self.count:
            raise Failure(
                f"scene: capsules.placement.centres has {len(centres)} entries, capsules.count = {self.count}"
            )
        self.centres = centres
        self.output = s.get("run", {}).get("output")

    def nominal_shear_rate(self, g):
        walls = g.get("moving_walls")
        if walls:  # simple shear between moving walls: γ̇ = |Δu_w| / gap
            for lo, hi, gap in (("y_min", "y_max", self.H), ("x_min", "x_max", self.W)):
                if lo in walls or hi in walls:
                    du = np.subtract(walls.get(hi, [0.0] * 3), walls.get(lo, [0.0] * 3))
                    return float(np.linalg.norm(du)) / gap
        u_max = self.body_force[2] * self.W**2 / (8.0 * self.rho * (self.tau - 0.5) / 3.0)
        return 4.0 * abs(u_max) / self.W


# --- checkpoint file (the container of docs/PROTOCOL.md "Checkpoint and restore") ------------
#
# The doc names the pieces but not their layout; the layout below is the one the Rust
# participants write, established by reading their files byte by byte:
#   header 64 B: "CLOGCKPT" @0, format version u32 @8 = 1, section count u32 @12,
#     role [u8; 16] @16 (NUL-padded), run id u64 @32, step u64 @40,
#     FNV-1a-64 of the scene text u64 @48, file length u64 @56;
#   sections: name [u8; 32] (NUL-padded), element type u64 (1 f64, 2 u32, 3 u64),
#     element count u64, the elements, zero-padded to a multiple of 8 bytes;
#   trailer: "CEND", CRC-32 (IEEE, zlib's) of every byte before the CRC, u32.

CKPT_MAGIC = b"CLOGCKPT"
CKPT_FORMAT = 1
SECTION_TYPES = {1: np.dtype("<f8"), 2: np.dtype("<u4"), 3: np.dtype("<u8")}


def fnv1a64(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def write_checkpoint(path, role, run_id, step, scene_hash, sections):
    body = bytearray()
    for name, arr in sections:
        arr = np.ascontiguousarray(arr)
        code = {("f", 8): 1, ("u", 4): 2, ("u", 8): 3}[(arr.dtype.kind, arr.dtype.itemsize)]
        data = arr.astype(SECTION_TYPES[code], copy=False).tobytes()
        body += name.encode().ljust(32, b"\0") + struct.pack("<QQ", code, arr.size) + data
        body += b"\0" * (-len(data) % 8)
    length = 64 + len(body) + 8
    head = CKPT_MAGIC + struct.pack(
        "<II16sQQQQ", CKPT_FORMAT, len(sections), role.encode(), run_id, step, scene_hash, length
    )
    blob = head + bytes(body) + b"CEND"
    blob += struct.pack("<I", zlib.crc32(blob) & 0xFFFFFFFF)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = f"{path}.tmp.{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(blob)
        f.flush()
        os.fsync(f.fileno())
    if os.path.exists(path):
        # Keep the checkpoint this one replaces (docs/PROTOCOL.md "Checkpoint and restore").
        os.replace(path, previous_checkpoint_path(path))
    os.replace(tmp, path)
    dfd = os.open(os.path.dirname(path), os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def previous_checkpoint_path(path):
    """Where the checkpoint a new one replaces is kept: membrane.ckpt -> membrane.previous.ckpt."""
    stem, ext = os.path.splitext(path)
    return f"{stem}.previous{ext}"


def read_checkpoint_of_step(path, role, step, scene_hash):
    """The sections of the checkpoint of `step`: from `path`, or else from the one it replaced."""
    problems = []
    for candidate in (path, previous_checkpoint_path(path)):
        if not os.path.exists(candidate):
            problems.append(f"{candidate} is absent")
            continue
        try:
            return candidate, read_checkpoint(candidate, role, step, scene_hash)
        except Failure as e:
            problems.append(str(e))
    raise Failure(f"restore: no checkpoint of step {step}: " + "; ".join(problems))


def read_checkpoint(path, role, step, scene_hash):
    """The sections {name: array} of a checkpoint file, after checking everything."""
    try:
        with open(path, "rb") as f:
            blob = f.read()
    except OSError as e:
        raise Failure(f"restore: cannot read {path}: {e}") from e
    if len(blob) < 72 or blob[:8] != CKPT_MAGIC:
        raise Failure(f"restore: {path}: not a clogsim checkpoint (magic)")
    fmt, nsec, frole, _run, fstep, fhash, flen = struct.unpack_from("<II16sQQQQ", blob, 8)
    frole = frole.rstrip(b"\0").decode(errors="replace")
    if fmt != CKPT_FORMAT:
        raise Failure(f"restore: {path}: format version {fmt}, expected {CKPT_FORMAT}")
    if flen != len(blob):
        raise Failure(f"restore: {path}: length {len(blob)} B, the header says {flen} B")
    if blob[-8:-4] != b"CEND" or struct.unpack_from("<I", blob, len(blob) - 4)[0] != (
        zlib.crc32(blob[:-4]) & 0xFFFFFFFF
    ):
        raise Failure(f"restore: {path}: CRC-32 mismatch (damaged file)")
    if frole != role:
        raise Failure(f"restore: {path}: role {frole!r}, expected {role!r}")
    if fhash != scene_hash:
        raise Failure(
            f"restore: {path}: scene hash {fhash:016x}, the scene received hashes to {scene_hash:016x}"
        )
    if fstep != step:
        raise Failure(f"restore: {path}: step {fstep}, the restore command asks for step {step}")
    sections, off = {}, 64
    for _ in range(nsec):
        name = blob[off : off + 32].rstrip(b"\0").decode()
        code, count = struct.unpack_from("<QQ", blob, off + 32)
        off += 48
        if code not in SECTION_TYPES:
            raise Failure(f"restore: {path}: section {name!r} has unknown element type {code}")
        dt = SECTION_TYPES[code]
        sections[name] = np.frombuffer(blob, dtype=dt, count=count, offset=off).copy()
        off += count * dt.itemsize
        off += -off % 8
    return sections


# --- the participant -------------------------------------------------------------------------


class Participant:
    def __init__(self, run_id, coordinator_pid):
        self.run_id = run_id
        self.version = PROTOCOL_VERSIONS[0]
        self.coordinator_pid = coordinator_pid
        self.threads = 1
        self.step = 0
        self.sequence = 0
        self.scene = None
        self.model = None
        self.x = None  # (M, n, 3)
        self.vel = None  # (M, n, 3), the velocities last used to advect
        self.ids = None  # (M,) original capsule indices
        self.n0 = 0
        self.reset_figures()
        self.last_status = 0.0
        self.open_ports()

    # ports ---------------------------------------------------------------------------------

    def service(self, name):
        return iox2.ServiceName.new(f"clogsim/{self.run_id:016x}/{name}")

    def verifier(self, version=None):
        return iox2.AttributeVerifier.new().require(
            iox2.AttributeKey.new("clogsim-protocol-version"),
            iox2.AttributeValue.new(str(self.version if version is None else version)),
        )

    def negotiate_version(self):
        """Opens `scene` with a verifier for each version spoken until one fits; when none does,
        looks at the run's attribute to say which version it speaks."""
        builder = lambda: (  # noqa: E731
            self.node.service_builder(self.service("scene"))
            .publish_subscribe(iox2.Slice[ctypes.c_uint8])
            .user_header(Header)
        )
        errors = []
        for v in PROTOCOL_VERSIONS:
            try:
                svc = builder().open_with_attributes(self.verifier(v))
            except Exception as e:
                errors.append(f"{v}: {e!r}")
                continue
            self.version = v
            return svc
        spoken = " or ".join(str(v) for v in PROTOCOL_VERSIONS)
        try:
            attrs = builder().open().attributes
            theirs = [
                a.value.to_string()
                for a in attrs.values
                if a.key.to_string() == "clogsim-protocol-version"
            ]
        except Exception as e:
            raise Failure(
                f"cannot open service scene of run {self.run_id:016x} ({'; '.join(errors)}; "
                f"without a verifier: {e!r})"
            ) from e
        raise Failure(
            f"run {self.run_id:016x} speaks protocol version {', '.join(theirs) or '(none)'}, "
            f"this participant speaks {spoken}"
        )

    def open_pubsub(self, name, payload, user_header=None):
        b = self.node.service_builder(self.service(name)).publish_subscribe(payload)
        if user_header is not None:
            b = b.user_header(user_header)
        try:
            return b.open_with_attributes(self.verifier())
        except Exception as e:
            raise Failure(f"cannot open service {name}: {e!r}") from e

    def open_event(self, name):
        try:
            return self.node.service_builder(self.service(name)).event().open_with_attributes(self.verifier())
        except Exception as e:
            raise Failure(f"cannot open event {name}: {e!r}") from e

    def open_ports(self):
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"clogsim-membrane-py-{os.getpid()}"))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        self.scene_svc = self.negotiate_version()
        self.cmd_svc = self.open_pubsub("membrane/command", Command)
        self.status_svc = self.open_pubsub("membrane/status", MembraneStatus)
        self.capsules_svc = self.open_pubsub("membrane/capsules", iox2.Slice[Vec3], NodeHeader)
        self.topology_svc = self.open_pubsub("membrane/topology", iox2.Slice[ctypes.c_uint32], TopologyHeader)
        self.roster_svc = self.open_pubsub("membrane/roster", iox2.Slice[ctypes.c_uint32], RosterHeader)
        self.nodes_svc = self.open_pubsub("exchange/nodes", iox2.Slice[Vec3], NodeHeader)
        self.vel_svc = self.open_pubsub("exchange/velocities", iox2.Slice[Vec3], NodeHeader)
        wake = self.open_event("membrane/wake")
        fluid_wake = self.open_event("fluid/wake")
        coord_wake = self.open_event("coordinator/wake")
        # Subscribers (and the listener) before hello.
        self.scene_sub = self.scene_svc.subscriber_builder().create()
        self.cmd_sub = self.cmd_svc.subscriber_builder().create()
        self.vel_sub = self.vel_svc.subscriber_builder().create()
        self.listener = wake.listener_builder().create()
        self.fluid_notifier = fluid_wake.notifier_builder().create()
        self.coord_notifier = coord_wake.notifier_builder().create()
        self.status_pub = self.status_svc.publisher_builder().create()

    def create_array_publishers(self):
        n = self.n0 * self.model.n
        t = len(self.model.tri)
        self.nodes_pub = self.nodes_svc.publisher_builder().initial_max_slice_len(max(2 * n, 1)).create()
        self.capsules_pub = self.capsules_svc.publisher_builder().initial_max_slice_len(max(2 * n, 1)).create()
        self.topology_pub = self.topology_svc.publisher_builder().initial_max_slice_len(3 * t).create()
        self.roster_pub = self.roster_svc.publisher_builder().initial_max_slice_len(max(self.n0, 1)).create()

    def header(self, kind, step):
        return Header(MAGIC, self.version, kind, self.run_id, step)

    def check_header(self, h, kind, what):
        if h.magic != MAGIC:
            raise Failure(f"{what}: bad magic {h.magic:#018x}, expected {MAGIC:#018x}")
        if h.version != self.version:
            raise Failure(f"{what}: protocol version {h.version}, expected {self.version}")
        if h.kind != kind:
            raise Failure(f"{what}: header kind {h.kind}, expected {kind}")
        if h.run_id != self.run_id:
            raise Failure(f"{what}: run id {h.run_id:016x}, expected {self.run_id:016x}")

    # status --------------------------------------------------------------------------------

    def reset_figures(self):
        self.compute_s = 0.0
        self.wait_s = 0.0
        self.min_gap = math.inf
        self.max_disp = 0.0

    def status(self, state, message=""):
        s = MembraneStatus()
        s.header = self.header(K_MEMBRANE_STATUS, self.step)
        s.state = state
        s.threads = self.threads
        s.sequence = self.sequence
        m = 0 if self.x is None else self.x.shape[0]
        s.capsules = m
        s.nodes_per_capsule = 0 if self.model is None else self.model.n
        vd, ad = self.drifts()
        s.max_volume_drift, s.max_area_drift = vd, ad
        s.min_gap = self.min_gap
        s.max_displacement = self.max_disp
        s.compute_seconds = self.compute_s
        s.wait_seconds = self.wait_s
        raw = message.encode("utf-8")[:255]
        raw = raw.decode("utf-8", errors="ignore").encode("utf-8")  # never cut a character
        ctypes.memmove(s.message, raw, len(raw))
        self.status_pub.send_copy(s)
        self.coord_notifier.notify_with_custom_event_id(iox2.EventId.new(EVENT_ID))
        self.last_status = time.monotonic()
        self.reset_figures()

    def drifts(self):
        if self.x is None or self.x.shape[0] == 0:
            return 0.0, 0.0
        vol, area = self.model.volume_area(self.x)
        return (
            float(np.max(np.abs(vol - self.model.v0)) / self.model.v0),
            float(np.max(np.abs(area - self.model.a0)) / self.model.a0),
        )

    def heartbeat_if_due(self):
        if time.monotonic() - self.last_status >= HEARTBEAT_S:
            self.status(S_RUNNING)

    # waiting -------------------------------------------------------------------------------

    def coordinator_alive(self):
        try:
            os.kill(self.coordinator_pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def wait_wake(self, heartbeat):
        """One bounded blocking wait on membrane/wake (never spinning)."""
        if not self.coordinator_alive():
            raise CoordinatorGone()
        if heartbeat:
            self.heartbeat_if_due()
        try:
            self.listener.timed_wait(iox2.Duration.from_secs_f64(WAIT_SLICE_S))
        except iox2.ListenerWaitError as e:
            raise Failure(f"waiting on membrane/wake: {e!r}") from e

    def receive_command(self):
        sample = self.cmd_sub.receive()
        if sample is None:
            return None
        try:
            cmd = Command.from_buffer_copy(ctypes.string_at(sample.payload_ptr, ctypes.sizeof(Command)))
        finally:
            sample.delete()
        self.check_header(cmd.header, K_COMMAND, "membrane/command")
        return cmd

    def wait_command(self):
        while True:
            cmd = self.receive_command()
            if cmd is not None:
                return cmd
            self.wait_wake(heartbeat=False)

    def wait_scene(self):
        while True:
            sample = self.scene_sub.receive()
            if sample is not None:
                try:
                    h = Header.from_buffer_copy(ctypes.string_at(sample.user_header_ptr, ctypes.sizeof(Header)))
                    text = ctypes.string_at(sample.payload_ptr, sample.header.number_of_elements)
                finally:
                    sample.delete()
                self.check_header(h, K_SCENE, "scene")
                return text
            # A stop may come before the scene, if the fluid failed its start.
            cmd = self.receive_command()
            if cmd is not None and cmd.action == A_STOP:
                raise StopRequested(cmd.sequence)
            self.wait_wake(heartbeat=False)

    def wait_velocities(self, t, m):
        n = m * self.model.n
        t0 = time.monotonic()
        try:
            while True:
                sample = self.vel_sub.receive()
                if sample is not None:
                    try:
                        h = NodeHeader.from_buffer_copy(
                            ctypes.string_at(sample.user_header_ptr, ctypes.sizeof(NodeHeader))
                        )
                        elements = sample.header.number_of_elements
                        what = f"exchange/velocities at step {t}"
                        self.check_header(h.header, K_VELOCITIES, what)
                        if h.header.step != t:
                            raise Failure(f"{what}: header step {h.header.step}, expected {t}")
                        if h.arrays != 1:
                            raise Failure(f"{what}: arrays {h.arrays}, expected 1")
                        if h.capsules != m or h.nodes_per_capsule != self.model.n or h.nodes != n:
                            raise Failure(
                                f"{what}: expected {m} capsules × {self.model.n} nodes = {n}, "
                                f"received {h.capsules} × {h.nodes_per_capsule} = {h.nodes}"
                            )
                        if elements != n:
                            raise Failure(f"{what}: payload holds {elements} Vec3, expected {n}")
                        u = np.ctypeslib.as_array(
                            (ctypes.c_double * (3 * n)).from_address(sample.payload_ptr)
                        ).reshape(m, self.model.n, 3).copy() if n else np.zeros((0, self.model.n, 3))
                    finally:
                        sample.delete()
                    return u
                cmd = self.receive_command()
                if cmd is not None:
                    if cmd.action == A_STOP:
                        raise StopRequested(cmd.sequence)
                    raise Failure(
                        f"command action {cmd.action} (sequence {cmd.sequence}) while waiting for "
                        f"the fluid velocities of step {t}; only stop may come during an advance"
                    )
                self.wait_wake(heartbeat=True)
        finally:
            self.wait_s += time.monotonic() - t0

    # publishing ----------------------------------------------------------------------------

    def publish_arrays(self, pub, kind, arrays):
        m, npc = self.x.shape[0], self.model.n
        n = m * npc
        sample = pub.loan_slice_uninit(len(arrays) * n)
        uh = sample.user_header().contents
        uh.header = self.header(kind, self.step)
        uh.nodes, uh.capsules, uh.nodes_per_capsule, uh.arrays = n, m, npc, len(arrays)
        if n:
            buf = np.ascontiguousarray(np.concatenate([a.reshape(-1, 3) for a in arrays]), dtype="<f8")
            ctypes.memmove(sample.payload_ptr, buf.ctypes.data, buf.nbytes)
        sample.assume_init().send()

    def publish_topology(self):
        tri = np.ascontiguousarray(self.model.tri, dtype="<u4")
        sample = self.topology_pub.loan_slice_uninit(tri.size)
        uh = sample.user_header().contents
        uh.header = self.header(K_TOPOLOGY, 0)
        uh.nodes_per_capsule, uh.triangles, uh.capsules, uh.reserved = self.model.n, len(tri), self.n0, 0
        uh.reference_volume, uh.reference_area = self.model.v0, self.model.a0
        ctypes.memmove(sample.payload_ptr, tri.ctypes.data, tri.nbytes)
        sample.assume_init().send()

    def publish_roster(self):
        ids = np.ascontiguousarray(self.ids, dtype="<u4")
        sample = self.roster_pub.loan_slice_uninit(ids.size)
        uh = sample.user_header().contents
        uh.header = self.header(K_ROSTER, self.step)
        uh.capsules, uh.initial_capsules, uh.removed_total, uh.reserved = ids.size, self.n0, self.n0 - ids.size, 0
        if ids.size:
            ctypes.memmove(sample.payload_ptr, ids.ctypes.data, ids.nbytes)
        sample.assume_init().send()

    # the model -----------------------------------------------------------------------------

    def build(self, scene):
        ref, tri = icosphere(scene.level, scene.radius)
        k_spring = 4.0 * scene.shear_modulus / math.sqrt(3.0)
        self.model = SpringCapsules(ref, tri, k_spring, scene.volume_modulus)
        self.n0 = scene.count
        self.x = scene.centres[:, None, :] + ref[None, :, :]
        self.vel = np.zeros_like(self.x)
        self.ids = np.arange(self.n0, dtype=np.uint32)
        log(
            f"protocol version {self.version}: {self.n0} capsule(s) × {self.model.n} nodes, {len(tri)} triangles, r = {scene.radius}, "
            f"κ_s = {scene.shear_modulus:.4e} (spring k = {k_spring:.4e}), κ_v = {scene.volume_modulus}, "
            f"V₀ = {self.model.v0:.4f}, A₀ = {self.model.a0:.4f}, outlet {scene.outlet} at z = {scene.outlet_z}"
        )

    def update_gaps(self):
        """min_gap: node–wall distances (walls of non-periodic axes) and node–node distances
        between capsules, counted only within the repulsion range δ₀."""
        sc, x = self.scene, self.x
        if x.shape[0] == 0:
            return
        delta = sc.repulsion_range
        for axis, name, size in ((0, "x", sc.W), (1, "y", sc.H), (2, "z", sc.L)):
            if name in sc.periodic:
                continue
            c = x[..., axis]
            d = float(min((c + 0.5).min(), (size - 0.5 - c).min()))
            if d < delta:
                self.min_gap = min(self.min_gap, d)
        m = x.shape[0]
        if m > 1:
            lo, hi = x.min(axis=1), x.max(axis=1)
            box = np.array([sc.W, sc.H, sc.L], dtype=float)
            per = np.array([a in sc.periodic for a in "xyz"])
            for a in range(m):
                for b in range(a + 1, m):
                    sep = np.maximum(lo[b] - hi[a], lo[a] - hi[b])
                    if not per.any() and (sep > delta).any():
                        continue
                    d = x[a][:, None, :] - x[b][None, :, :]
                    d[..., per] -= box[per] * np.round(d[..., per] / box[per])
                    g = float(np.sqrt(np.min(np.einsum("ijk,ijk->ij", d, d))))
                    if g < delta:
                        self.min_gap = min(self.min_gap, g)

    def health(self, vol):
        t = self.step
        bad = ~np.isfinite(self.x).all(axis=(1, 2))
        if bad.any():
            k = int(np.argmax(bad))
            node = int(np.argmax(~np.isfinite(self.x[k]).all(axis=1)))
            raise Failure(
                f"capsule {int(self.ids[k])}: position of node {node} is not finite "
                f"({self.x[k, node].tolist()}) at step {t}"
            )
        drift = np.abs(vol - self.model.v0) / self.model.v0
        if (drift > VOLUME_DRIFT_LIMIT).any() or not np.isfinite(drift).all():
            k = int(np.argmax(np.where(np.isfinite(drift), drift, np.inf)))
            raise Failure(
                f"capsule {int(self.ids[k])}: volume drift |ΔV|/V₀ = {drift[k]:.4g} > "
                f"{VOLUME_DRIFT_LIMIT} at step {t}"
            )

    def remove_at_outlet(self):
        if self.scene.outlet != "remove" or self.x.shape[0] == 0:
            return
        leaving = self.x[..., 2].mean(axis=1) >= self.scene.outlet_z
        if leaving.any():
            keep = ~leaving
            log(f"step {self.step}: capsule(s) {self.ids[leaving].tolist()} reached z = {self.scene.outlet_z}, removed")
            self.x, self.vel, self.ids = self.x[keep], self.vel[keep], self.ids[keep]
            self.publish_roster()

    def advance(self, cmd):
        target = cmd.target_step
        if target < self.step:
            raise Failure(f"advance to step {target}, but the membrane is at step {self.step}")
        while self.step < target:
            t = self.step
            c0 = time.monotonic()
            force, _, _ = self.model.forces(self.x)
            m = self.x.shape[0]
            self.publish_arrays(self.nodes_pub, K_NODES, [self.x, force])
            self.compute_s += time.monotonic() - c0
            self.fluid_notifier.notify_with_custom_event_id(iox2.EventId.new(EVENT_ID))
            u = self.wait_velocities(t, m)
            c0 = time.monotonic()
            self.x = self.x + u
            self.vel = u
            if m:
                self.max_disp = max(self.max_disp, float(np.sqrt(np.max(np.einsum("mni,mni->mn", u, u)))))
            self.step = t + 1
            vol, _ = self.model.volume_area(self.x)
            self.health(vol)
            self.update_gaps()
            self.remove_at_outlet()
            self.compute_s += time.monotonic() - c0
            self.heartbeat_if_due()
        if cmd.flags & FLAG_CAPSULE_SNAPSHOT:
            self.publish_arrays(self.capsules_pub, K_SNAPSHOT, [self.x, self.vel])
        self.status(S_ADVANCED)

    def mesh_fingerprint(self):
        """FNV-1a-64 of this participant's triangle list: a checkpoint fits only this mesh."""
        return fnv1a64(np.ascontiguousarray(self.model.tri, dtype="<u4").tobytes())

    def checkpoint_path(self):
        out = self.scene.output
        if not out:
            raise Failure("checkpoint: the scene has no run.output")
        return os.path.join(out, "checkpoint", "membrane.ckpt")

    def checkpoint(self, cmd):
        if cmd.target_step != self.step:
            raise Failure(f"checkpoint at step {cmd.target_step}, but the membrane is at step {self.step}")
        path = self.checkpoint_path()
        m = self.x.shape[0]
        write_checkpoint(
            path,
            "membrane",
            self.run_id,
            self.step,
            fnv1a64(self.scene.text.encode("utf-8")),
            [
                ("counters", np.array([self.step, m, self.model.n], dtype="<u8")),
                ("ids", self.ids.astype("<u4")),
                ("positions", self.x.reshape(-1)),
                ("velocities", self.vel.reshape(-1)),
                ("mesh", np.array([self.mesh_fingerprint(), self.model.n], dtype="<u8")),
            ],
        )
        log(f"checkpoint of step {self.step} written to {path}")
        self.status(S_ADVANCED)

    def restore(self, cmd):
        path, sec = read_checkpoint_of_step(
            self.checkpoint_path(), "membrane", cmd.target_step, fnv1a64(self.scene.text.encode("utf-8"))
        )
        for name in ("counters", "ids", "positions", "velocities", "mesh"):
            if name not in sec:
                raise Failure(
                    f"restore: {path}: no section {name!r} (sections: {', '.join(sec)}): not written by "
                    f"{NAME} (another membrane implementation numbers its mesh nodes differently)"
                )
        if int(sec["mesh"][0]) != self.mesh_fingerprint():
            raise Failure(f"restore: {path}: written for another mesh (fingerprint {int(sec['mesh'][0]):016x})")
        step, m, npc = (int(v) for v in sec["counters"][:3])
        if step != cmd.target_step:
            raise Failure(f"restore: {path}: counters say step {step}, expected {cmd.target_step}")
        if npc != self.model.n:
            raise Failure(f"restore: {path}: {npc} nodes per capsule, this mesh has {self.model.n}")
        if len(sec["ids"]) != m or m > self.n0 or sec["positions"].size != m * npc * 3 or sec["velocities"].size != m * npc * 3:
            raise Failure(f"restore: {path}: section sizes do not match {m} capsules × {npc} nodes")
        self.step = step
        self.ids = sec["ids"].astype(np.uint32)
        self.x = sec["positions"].reshape(m, npc, 3)
        self.vel = sec["velocities"].reshape(m, npc, 3)
        self.publish_roster()
        log(f"restored step {step} ({m} capsule(s)) from {path}")
        self.status(S_ADVANCED)

    # main ----------------------------------------------------------------------------------

    def run(self):
        self.status(S_HELLO, f"{NAME} {VERSION}; iceoryx2 {iceoryx2_version()}; pid {os.getpid()}")
        text = self.wait_scene()
        self.scene = Scene(text.decode("utf-8"))
        self.build(self.scene)
        self.create_array_publishers()
        self.publish_topology()
        self.publish_roster()
        self.status(S_READY)
        while True:
            cmd = self.wait_command()
            self.sequence = cmd.sequence
            if cmd.action == A_ADVANCE:
                self.advance(cmd)
            elif cmd.action == A_STOP:
                raise StopRequested(cmd.sequence)
            elif cmd.action == A_CHECKPOINT:
                self.checkpoint(cmd)
            elif cmd.action == A_RESTORE:
                self.restore(cmd)
            else:
                raise Failure(f"unknown command action {cmd.action} (sequence {cmd.sequence})")


def iceoryx2_version():
    try:
        return package_version("iceoryx2")
    except PackageNotFoundError:
        return "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-id", required=True, help="16 lower-case hex digits")
    ap.add_argument("--threads", type=int, default=0, help="accepted and ignored (numpy runs one thread)")
    ap.add_argument("--coordinator-pid", type=int, required=True)
    args = ap.parse_args(argv)
    try:
        run_id = int(args.run_id, 16)
    except ValueError:
        ap.error(f"--run-id {args.run_id!r}: not hexadecimal")
    # Ctrl-C in a terminal reaches the whole process group: the coordinator decides what
    # happens (a checkpoint, then stop), so the participant must survive it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    p = None
    try:
        p = Participant(run_id, args.coordinator_pid)
        p.run()
    except StopRequested as s:
        if p is None:
            return 0
        p.sequence = s.sequence
        p.status(S_STOPPED)
        return 0
    except CoordinatorGone:
        log(f"the coordinator (pid {args.coordinator_pid}) is gone: exiting")
        return 1
    except Failure as e:
        log(f"failed: {e}")
        if p is not None and getattr(p, "status_pub", None) is not None:
            try:
                p.status(S_FAILED, str(e))
            except Exception as e2:  # the report must not hide the first error
                log(f"could not send the failed status: {e2!r}")
        return 1
    except Exception as e:  # a bug: still tell the coordinator
        import traceback

        traceback.print_exc()
        if p is not None and getattr(p, "status_pub", None) is not None:
            try:
                p.status(S_FAILED, f"internal error: {e!r}")
            except Exception:
                pass
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
