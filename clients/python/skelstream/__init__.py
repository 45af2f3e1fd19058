"""Python client of a running skelstream pipeline.

ctypes mirrors of the shared-memory messages of ``protocol/src/lib.rs``
(their type names are the Rust ``#[type_name]``s, and their layout is
checked against the Rust one by ``skelstream protocol-layout``, see
``check_layout``), an iterator over poses, and zero-copy NumPy views of
frames and distance maps.

    import skelstream
    client = skelstream.connect("skelstream", prefix="iox2_")
    for pose in client.poses(timeout=1.0):
        print(pose.seq, pose.params)
"""

import ctypes
import json
import subprocess
import time
from dataclasses import dataclass
from typing import Iterator, List, Optional

import iceoryx2 as iox2
import numpy as np

MAX_DOF = 32
MAX_EFFECTORS = 16
MAX_NODES = 256
MAX_EDGES = 256
MAX_POINTS = 4096
MODEL_NAME_LEN = 32
STAGES = ["source", "distmap", "skeleton", "tracker"]
POSE_STATUS = {1: "tracked", 2: "lost", 3: "reacquired", 4: "searching"}
POSE_FLAG_CUT, POSE_FLAG_CALIBRATING = 1, 2


def _named(name):
    def deco(cls):
        cls.type_name = staticmethod(lambda: name)
        return cls

    return deco


@_named("skelstream::Stamp/v1")
class Stamp(ctypes.Structure):
    _fields_ = [("received_ns", ctypes.c_uint64), ("published_ns", ctypes.c_uint64)]


@_named("skelstream::Trace/v1")
class Trace(ctypes.Structure):
    _fields_ = [("capture_ns", ctypes.c_uint64), ("stages", Stamp * 4)]


@_named("skelstream::Head/v2")
class Head(ctypes.Structure):
    _fields_ = [("seq", ctypes.c_uint64), ("index", ctypes.c_uint64),
                ("origin", ctypes.c_uint32), ("_reserved", ctypes.c_uint32),
                ("origin_index", ctypes.c_uint64), ("trace", Trace)]


@_named("skelstream::FrameHeader/v2")
class FrameHeader(ctypes.Structure):
    _fields_ = [
        ("head", Head),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("stride", ctypes.c_uint32),
        ("format", ctypes.c_uint32),
    ]


@_named("skelstream::DistHeader/v2")
class DistHeader(ctypes.Structure):
    _fields_ = [
        ("head", Head),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("method", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]


@_named("skelstream::SkelNode/v1")
class SkelNode(ctypes.Structure):
    _fields_ = [
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("radius", ctypes.c_float),
        ("degree", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
    ]


@_named("skelstream::SkelEdge/v1")
class SkelEdge(ctypes.Structure):
    _fields_ = [
        ("a", ctypes.c_uint32),
        ("b", ctypes.c_uint32),
        ("length", ctypes.c_float),
        ("points_start", ctypes.c_uint32),
        ("points_end", ctypes.c_uint32),
    ]


@_named("skelstream::SkelPoint/v1")
class SkelPoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("radius", ctypes.c_float)]


@_named("skelstream::Skeleton/v2")
class Skeleton(ctypes.Structure):
    _fields_ = [
        ("head", Head),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("node_count", ctypes.c_uint32),
        ("edge_count", ctypes.c_uint32),
        ("point_count", ctypes.c_uint32),
        ("node_total", ctypes.c_uint32),
        ("edge_total", ctypes.c_uint32),
        ("point_total", ctypes.c_uint32),
        ("overflow", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("nodes", SkelNode * MAX_NODES),
        ("edges", SkelEdge * MAX_EDGES),
        ("points", SkelPoint * MAX_POINTS),
    ]


@_named("skelstream::Pose/v3")
class Pose(ctypes.Structure):
    _fields_ = [
        ("head", Head),
        ("model", ctypes.c_uint8 * MODEL_NAME_LEN),
        ("dof", ctypes.c_uint32),
        ("effector_count", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("matched_count", ctypes.c_uint32),
        ("residual", ctypes.c_double),
        ("scale", ctypes.c_double),
        ("confidence", ctypes.c_double),
        ("capture_realtime_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("params", ctypes.c_double * MAX_DOF),
        ("effectors", (ctypes.c_double * 2) * MAX_EFFECTORS),
        ("matched", ctypes.c_uint8 * MAX_EFFECTORS),
    ]


@_named("skelstream::GroundTruth/v1")
class GroundTruth(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("dof", ctypes.c_uint32),
        ("effector_count", ctypes.c_uint32),
        ("params", ctypes.c_double * MAX_DOF),
        ("effectors", (ctypes.c_double * 2) * MAX_EFFECTORS),
    ]


@_named("skelstream::Quantiles/v1")
class Quantiles(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint64) for n in ("count", "p50", "p90", "p99", "p999", "max")]


@_named("skelstream::StageMetrics/v1")
class StageMetrics(ctypes.Structure):
    _fields_ = [
        ("stage", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("restarts", ctypes.c_uint32),
        ("done", ctypes.c_uint32),
    ] + [
        (n, ctypes.c_uint64)
        for n in (
            "snapshot", "inputs_seen", "published", "processed", "dropped", "errors",
            "overflows", "late", "steady_allocs", "steady_frames", "cpu_ns", "wall_ns", "time_ns",
        )
    ] + [("compute", Quantiles), ("hop", Quantiles), ("end_to_end", Quantiles)]


MESSAGES = [Stamp, Trace, Head, FrameHeader, DistHeader, SkelNode, SkelEdge, SkelPoint,
            Skeleton, Pose, GroundTruth, Quantiles, StageMetrics]


CAPACITIES = {"MAX_DOF": MAX_DOF, "MAX_EFFECTORS": MAX_EFFECTORS, "MAX_NODES": MAX_NODES,
              "MAX_EDGES": MAX_EDGES, "MAX_POINTS": MAX_POINTS, "MODEL_NAME_LEN": MODEL_NAME_LEN,
              "STAGES": len(STAGES)}


def rust_type(t) -> str:
    """A ctypes type written as ``skelstream protocol-layout`` writes the
    Rust one: ``u64``, ``f32``, ``[f64; 32]``, ``Stamp``."""
    if isinstance(t, type) and issubclass(t, ctypes.Array):
        return f"[{rust_type(t._type_)}; {t._length_}]"
    if isinstance(t, type) and issubclass(t, ctypes.Structure):
        return t.__name__
    code, bits = t._type_, 8 * ctypes.sizeof(t)
    if code in "BHILQ":
        return f"u{bits}"
    if code in "bhilq":
        return f"i{bits}"
    if code in "fd":
        return f"f{bits}"
    if code == "?":
        return "bool"
    raise TypeError(f"no Rust type for {t}")


def layout() -> dict:
    """The layout of the mirrors, as ``skelstream protocol-layout`` prints
    the Rust one: {"types": {type name: {"size": .., "fields": {name:
    {"offset": .., "type": ..}}}}, "capacities": {"MAX_DOF": .., ...}}."""
    return {
        "types": {
            t.type_name(): {
                "size": ctypes.sizeof(t),
                "fields": {name: {"offset": getattr(t, name).offset, "type": rust_type(ty)}
                           for name, ty in t._fields_},
            }
            for t in MESSAGES
        },
        "capacities": dict(CAPACITIES),
    }


def layout_differences(rust: dict, mine: dict) -> List[str]:
    """Every difference, one line each: a type, field, offset, field type,
    size or capacity that is not the same on both sides."""
    out = []
    rt, mt = rust.get("types", {}), mine.get("types", {})
    for name in sorted(set(rt) | set(mt)):
        if name not in mt:
            out.append(f"{name}: no Python mirror")
            continue
        if name not in rt:
            out.append(f"{name}: not a Rust message")
            continue
        r, m = rt[name], mt[name]
        if r["size"] != m["size"]:
            out.append(f"{name}: size {m['size']}, Rust {r['size']}")
        for f in sorted(set(r["fields"]) | set(m["fields"])):
            a, b = r["fields"].get(f), m["fields"].get(f)
            if a != b:
                out.append(f"{name}.{f}: Python {b}, Rust {a}")
    rc, mc = rust.get("capacities", {}), mine.get("capacities", {})
    for k in sorted(set(rc) | set(mc)):
        if rc.get(k) != mc.get(k):
            out.append(f"{k}: Python {mc.get(k)}, Rust {rc.get(k)}")
    return out


def check_layout(skelstream_binary: str = "skelstream") -> None:
    """Raises if any mirror differs from the Rust layout, as printed by
    ``skelstream protocol-layout``: field by field, offsets and types, and
    the capacities."""
    rust = json.loads(subprocess.run([skelstream_binary, "protocol-layout"], check=True,
                                     capture_output=True, text=True).stdout)
    diff = layout_differences(rust, layout())
    if diff:
        raise RuntimeError("the Python mirrors differ from the Rust layout:\n" + "\n".join(diff))


@dataclass
class PoseView:
    """A pose, copied out of shared memory into Python values."""

    seq: int
    capture_ns: int
    model: str
    status: str
    params: List[float]
    effectors: List[List[float]]
    matched: List[bool]
    residual: float
    end_to_end_us: float
    #: The model's scale (1: nominal; estimated by ``[tracker] calibrate``).
    scale: float = 1.0
    #: How much to trust the pose, 0 to 1 (0 when not tracked).
    confidence: float = 0.0
    #: Capture time on CLOCK_REALTIME, ns since the Unix epoch.
    capture_realtime_ns: int = 0
    #: The fit stopped at the tracker's budget.
    cut: bool = False
    #: Where its frame entered the pipeline: 0 for the pipeline's own
    #: source, else the stage and slot of another publisher (Head.origin).
    origin: int = 0


def _pose_view(p: Pose) -> PoseView:
    name = bytes(p.model).split(b"\0", 1)[0].decode("utf-8", "replace")
    dof, ne = min(p.dof, MAX_DOF), min(p.effector_count, MAX_EFFECTORS)
    t = p.head.trace
    return PoseView(
        seq=p.head.seq,
        capture_ns=t.capture_ns,
        model=name,
        status=POSE_STATUS.get(p.status, "unknown"),
        params=list(p.params[:dof]),
        effectors=[list(p.effectors[e]) for e in range(ne)],
        matched=[bool(m) for m in p.matched[:ne]],
        residual=p.residual,
        end_to_end_us=(t.stages[3].published_ns - t.capture_ns) / 1e3,
        scale=p.scale,
        confidence=p.confidence,
        capture_realtime_ns=p.capture_realtime_ns,
        cut=bool(p.flags & POSE_FLAG_CUT),
        origin=p.head.origin,
    )


class Client:
    """A connection to one pipeline (its name, and its iceoryx2 resource prefix)."""

    def __init__(self, pipeline: str, prefix: str = "iox2_"):
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(prefix)
        self.pipeline = pipeline
        self.node = (iox2.NodeBuilder.new().config(cfg)
                     .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                     .create(iox2.ServiceType.Ipc))

    def _name(self, topic: str):
        return iox2.ServiceName.new(f"{self.pipeline}/{topic}")

    def _listener(self, topic: str):
        return self.node.service_builder(self._name(topic)).event().open().listener_builder().create()

    def _subscriber(self, topic: str, payload, header=None):
        b = self.node.service_builder(self._name(topic)).publish_subscribe(payload)
        if header is not None:
            b = b.user_header(header)
        return b.open().subscriber_builder().create()

    def _open(self, topic, payload, header, timeout: float):
        """The subscriber and listener of a topic, waiting (up to `timeout`
        seconds) for the pipeline to create them."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self._subscriber(topic, payload, header), self._listener(topic)
            except Exception as e:  # the service does not exist yet
                if time.monotonic() > deadline:
                    raise TimeoutError(f"pipeline {self.pipeline!r}: no {topic} service within {timeout} s ({e})")
                time.sleep(0.05)

    def _stream(self, topic, payload, header, timeout: float):
        """Samples as they come; stops after `timeout` seconds without one."""
        sub, listener = self._open(topic, payload, header, timeout)
        while True:
            sample = sub.receive()
            if sample is not None:
                yield sample
                continue
            if not listener.timed_wait(iox2.Duration.from_secs_f64(timeout)):
                return

    def poses(self, timeout: float = 5.0) -> Iterator[PoseView]:
        """The poses, in order, copied out of shared memory."""
        for s in self._stream("pose", Pose, None, timeout):
            yield _pose_view(s.payload().contents)

    def metrics(self, timeout: float = 5.0) -> Iterator[StageMetrics]:
        """Every stage's metrics snapshots, copied out of shared memory."""
        for s in self._stream("metrics", StageMetrics, None, timeout):
            yield StageMetrics.from_buffer_copy(s.payload().contents)

    def frames(self, timeout: float = 5.0) -> Iterator["ArrayView"]:
        """The frames: zero-copy NumPy views (height × width, uint8) valid while the view is alive."""
        for s in self._stream("frames", iox2.Slice[ctypes.c_uint8], FrameHeader, timeout):
            h = s.user_header().contents
            yield ArrayView(s, h, np.uint8, (h.height, h.width), h.stride)

    def camera(self, timeout: float = 5.0) -> Iterator["ArrayView"]:
        """The gray frames the silhouettes were segmented from (a pipeline
        run with ``--publish-gray``), zero-copy, under their silhouette's seq."""
        for s in self._stream("camera", iox2.Slice[ctypes.c_uint8], FrameHeader, timeout):
            h = s.user_header().contents
            yield ArrayView(s, h, np.uint8, (h.height, h.width), h.stride)

    def distmaps(self, timeout: float = 5.0) -> Iterator["ArrayView"]:
        """The distance maps: zero-copy NumPy views (height × width, float32)."""
        for s in self._stream("distmap", iox2.Slice[ctypes.c_float], DistHeader, timeout):
            h = s.user_header().contents
            yield ArrayView(s, h, np.float32, (h.height, h.width), h.width * 4)


class ArrayView:
    """A NumPy view of a sample in shared memory. The sample stays loaned
    while this object lives: keep it short (``del`` it), or copy the array."""

    def __init__(self, sample, header, dtype, shape, stride_bytes):
        self.sample, self.header = sample, header
        payload = sample.payload()
        itemsize = np.dtype(dtype).itemsize
        buf = (ctypes.c_uint8 * (payload.len() * itemsize)).from_address(payload.as_ptr())
        flat = np.frombuffer(buf, dtype=dtype)
        self.array = np.lib.stride_tricks.as_strided(
            flat, shape=shape, strides=(stride_bytes, itemsize), writeable=False)

    @property
    def seq(self) -> int:
        return self.header.head.seq


def connect(pipeline: str, prefix: str = "iox2_") -> Client:
    return Client(pipeline, prefix)


# The wire format of the Zenoh bridge (clients/bridge/src/lib.rs): an
# 8-byte tag b"SKS\0", u16 layout version, u16 kind (little-endian), then
# the message's own bytes.
WIRE_MAGIC = b"SKS\0"
WIRE_VERSION = 3
WIRE_KINDS = {1: Pose, 2: Skeleton, 3: StageMetrics, 4: FrameHeader}


def decode_wire(data: bytes):
    """(message, rest) of a bridge message: a ctypes copy of the message
    (a Pose, Skeleton, StageMetrics or FrameHeader) and the bytes after it
    (a frame's pixels). Raises ValueError on anything else."""
    data = bytes(data)
    if len(data) < 8 or data[:4] != WIRE_MAGIC:
        raise ValueError("not a skelstream message")
    version = int.from_bytes(data[4:6], "little")
    kind = int.from_bytes(data[6:8], "little")
    if version != WIRE_VERSION:
        raise ValueError(f"layout version {version}, this client reads {WIRE_VERSION}")
    t = WIRE_KINDS.get(kind)
    if t is None:
        raise ValueError(f"unknown message kind {kind}")
    n = ctypes.sizeof(t)
    if len(data) < 8 + n or (t is not FrameHeader and len(data) != 8 + n):
        raise ValueError(f"{t.__name__} message of {len(data) - 8} bytes")
    return t.from_buffer_copy(data, 8), data[8 + n:]
