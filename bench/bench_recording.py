"""Trial recording: TrialWriter's write throughput vs the bare `mcap.writer.Writer`, and trial size.

The workload is a default trial: a rendered 6-8-object scene's 4 views at
640x480 (RGB + depth + calibration + pose), 100 execution frames of 320x240
(crops of the front view, moved a little each frame) and 100 end-effector
poses at 5 Hz, 2000 joint states at 100 Hz, and the trial's JSON messages.
It is one list of events (`Workload.events`), replayed in the same order by
every writer that starts from Python objects.

Write throughput, two comparisons, like for like:

- `toolkit` vs `bare` (the target of issue 9, >= 0.8). Both start from the
  same Python objects and write the same messages with the same schemas,
  channels, zstd compression and chunk size. `toolkit` is TrialWriter (it
  validates, checks log-time order, quantises depth, serialises protobuf and
  JSON, encodes the JPEG frames, keeps small topics in chunks of their own,
  flushes once per second of trial time as a trial running in real time
  would). `bare` is `mcap.writer.Writer` fed by the plainest serialisation a
  user would write by hand (`plain_*` below): `json.dumps` of the same
  payload dicts, `SerializeToString` of the same foxglove protobuf messages,
  `cv2.imencode` JPEG at the same quality, depth to uint16 mm with
  `np.rint(depth_m * 1000)`; no checks, chunks by size only. Before timing,
  the two files are checked to hold the same messages (protobuf bytes equal,
  JSON equal once parsed; the bare JSON has json.dumps' default spaces).
- `file_layer` vs `bare_bytes`: TrialWriter's file layer alone
  (`ChunkedMcap`, with the once-a-second flushes) and the bare writer, both
  handed the very bytes TrialWriter produced (read back from its file): the
  cost of the file layout alone, with serialisation out of the picture.

Repetitions interleave the four writers (the order alternates) and the
plain serialisation timed alone (`plain_serialisation_median_s`: what of
`bare`'s time is serialisation); figures are ratios of median times; MB/s
counts TrialWriter's serialised message bytes for every row. Wall time is
the figure of record; the process's CPU time (`cpu_median_s`) is reported
beside it because on shared, loaded cores a burst of another job's work
lands on some repetitions and not others, which moves wall-time ratios of 7
repetitions by +-0.2 from run to run and CPU-time ratios far less. Also measured:
the default trial's bytes against the 8 MB budget, and the time and
compressed chunk bytes to read the small topics (and the trial's JSON
topics alone) from TrialWriter's file vs the bare writer's, whose chunks mix
images and small topics.

    python -m bench.bench_recording --reps 7
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.perception.observation import Observation
from toolkit.recording import TrialWriter, open_trial, schema
from toolkit.recording.writer import DEFAULT_CHUNK_SIZE
from toolkit.sim.robot import JointState

BUDGET_BYTES = 8_000_000
JPEG_QUALITY = 90  # TrialWriter's default
FILM_VIEW = "front"
T0_NS = 1_760_000_000_000_000_000
JOINTS = (*(f"joint{i}" for i in range(1, 8)), "finger_left", "finger_right")
METADATA = {
    "trial_id": "bench",
    "run_id": "bench",
    "kind": "manipulation",
    "condition": "with_naming",
    "instruction_id": "bench-0",
    "git_commit": "bench",
}


Event = tuple[str, int, Any]  # (kind, log time ns, what): the calls a trial makes, in order


@dataclass
class Workload:
    observations: list[Observation]
    film: list[tuple[int, np.ndarray]]
    joint_states: list[JointState]
    poses: list[tuple[int, np.ndarray, np.ndarray]]
    json: list[tuple[str, dict[str, Any], int]]
    events: list[Event]


def make_workload(seed: int) -> Workload:
    import cv2

    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild, sample_scene

    catalog = default_catalog()
    with SceneRenderer(rebuild(sample_scene(seed, catalog, object_range=(6, 8)), catalog)) as renderer:
        frames = renderer.render_views()
    observations = [
        replace(f.observation, depth_m=schema.quantise_depth_m(f.observation.depth_m), time_ns=T0_NS)
        for f in frames
    ]
    rng = np.random.default_rng(seed)
    big = cv2.resize(observations[0].rgb, (336, 252), interpolation=cv2.INTER_AREA)
    film, joint_states, poses = [], [], []
    for i in range(2000):
        t = T0_NS + 1_000_000 + i * 10_000_000
        joint_states.append(JointState(t, JOINTS, tuple(rng.normal(size=9)), tuple(rng.normal(size=9))))
        if i % 20 == 0:
            dx, dy = rng.integers(0, 16, 2)
            film.append((t, np.ascontiguousarray(big[dy : dy + 240, dx : dx + 320])))
            quat = rng.normal(size=4)
            poses.append((t, rng.normal(size=3), quat / np.linalg.norm(quat)))
    prediction = {
        "instruction_class": "pick-and-place",
        "phrases": [{"text": "the mug", "start": 0, "end": 7}],
    }
    json_messages = [
        (schema.GROUND_TRUTH_TOPIC, {"scene_id": f"seed{seed}", "objects": list(range(8))}, T0_NS),
        (schema.INSTRUCTION_TOPIC, {"text": "put the teacup on the blue mug"}, T0_NS + 1),
        *[
            (schema.PREDICTION_TOPIC, {"view": o.view, **prediction}, T0_NS + 2 + i)
            for i, o in enumerate(frames)
        ],
        (schema.SCORES_TOPIC, {"view": "front", "scores": rng.random(8).tolist()}, T0_NS + 10),
    ]
    outcome = (schema.OUTCOME_TOPIC, {"success": True, "reason": "placed", "executed": True}, t + 1)
    work = Workload(observations, film, joint_states, poses, [*json_messages, outcome], [])
    work.events.extend(trial_events(work))
    return work


def trial_events(work: Workload) -> list[Event]:
    """The calls of a trial in log-time order: the ground truth, the observations (all at T0),
    the trial's JSON, then execution (a joint state every 10 ms, an end-effector pose and a
    frame every 200 ms), a flush every second of trial time as a real-time trial would have
    (`flush`, TrialWriter only: the bare writer chunks by size alone), the outcome last."""
    events: list[Event] = []
    for topic, payload, t in work.json[:-1]:
        if t == T0_NS + 1:
            events.extend(("observation", obs.time_ns, obs) for obs in work.observations)
        events.append(("json", t, (topic, payload)))
    film = {t: rgb for t, rgb in work.film}
    poses = {t: (position, quat) for t, position, quat in work.poses}
    for i, js in enumerate(work.joint_states):
        if i % 100 == 99:
            events.append(("flush", js.time_ns, None))
        events.append(("joint_state", js.time_ns, js))
        if js.time_ns in poses:
            events.append(("end_effector", js.time_ns, poses[js.time_ns]))
        if js.time_ns in film:
            events.append(("frame", js.time_ns, film[js.time_ns]))
    topic, payload, t = work.json[-1]
    events.append(("json", t, (topic, payload)))
    return events


def write_toolkit(path: Path, events: list[Event]) -> None:
    path.unlink(missing_ok=True)
    with TrialWriter(path, metadata=METADATA, chunk_size=DEFAULT_CHUNK_SIZE, jpeg_quality=JPEG_QUALITY) as w:
        for kind, t, item in events:
            if kind == "joint_state":
                w.joint_state(item)
            elif kind == "end_effector":
                w.end_effector(item[0], item[1], t)
            elif kind == "frame":
                w.execution_frame(FILM_VIEW, item, t)
            elif kind == "observation":
                w.observation(item)
            elif kind == "json":
                w.json(item[0], item[1], t)
            elif kind == "flush":
                w.flush()


# ---- the bare writer from the same objects, serialised the plain way -----------------------------


def plain_stamp(time_ns: int) -> Timestamp:
    return Timestamp(seconds=time_ns // 1_000_000_000, nanos=time_ns % 1_000_000_000)


def plain_transforms(child: str, translation_m: np.ndarray, quat_xyzw: np.ndarray, time_ns: int) -> bytes:
    x, y, z = translation_m.tolist()
    qx, qy, qz, qw = quat_xyzw.tolist()
    transform = FrameTransform(
        timestamp=plain_stamp(time_ns),
        parent_frame_id=schema.WORLD_FRAME,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
    )
    return FrameTransforms(transforms=[transform]).SerializeToString()


def plain_observation(obs: Observation) -> list[tuple[str, bytes]]:
    """An observation's five messages as a user would write them by hand."""
    t, view, frame = obs.time_ns, obs.view, f"camera_{obs.view}"
    h, w = obs.rgb.shape[:2]
    intr = obs.intrinsics
    cx, cy = intr.cx - 0.5, intr.cy - 0.5  # the schema's pixel centres (schema.py)
    depth_mm = np.rint(obs.depth_m * 1000).astype(np.uint16)
    pose = obs.world_from_camera
    pose_payload = {
        "stamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000},
        "parent_frame_id": schema.WORLD_FRAME,
        "child_frame_id": frame,
        "world_from_camera": pose.tolist(),
    }
    calibration = CameraCalibration(
        timestamp=plain_stamp(t),
        frame_id=frame,
        width=w,
        height=h,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[intr.fx, 0.0, cx, 0.0, intr.fy, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[intr.fx, 0.0, cx, 0.0, 0.0, intr.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
    rgb = RawImage(
        timestamp=plain_stamp(t),
        frame_id=frame,
        width=w,
        height=h,
        encoding="rgb8",
        step=3 * w,
        data=obs.rgb.tobytes(),
    )
    depth = RawImage(
        timestamp=plain_stamp(t),
        frame_id=frame,
        width=w,
        height=h,
        encoding="16UC1",
        step=2 * w,
        data=depth_mm.tobytes(),
    )
    quat = schema.quat_xyzw_from_rotation(pose[:3, :3])
    return [
        (f"/camera/{view}/rgb", rgb.SerializeToString()),
        (f"/camera/{view}/depth", depth.SerializeToString()),
        (f"/camera/{view}/calibration", calibration.SerializeToString()),
        (f"/camera/{view}/pose", json.dumps(pose_payload).encode()),
        ("/tf", plain_transforms(frame, pose[:3, 3], quat, t)),
    ]


def plain_joint_state(js: JointState) -> bytes:
    sec, nsec = divmod(js.time_ns, 1_000_000_000)
    payload = {
        "stamp": {"sec": sec, "nsec": nsec},
        "names": js.names,
        "positions": js.positions,
        "velocities": js.velocities,
    }
    return json.dumps(payload).encode()


def plain_frame(view: str, rgb: np.ndarray, time_ns: int) -> bytes:
    import cv2

    _, jpeg = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    )
    msg = CompressedImage(
        timestamp=plain_stamp(time_ns), frame_id=f"camera_{view}", data=jpeg.tobytes(), format="jpeg"
    )
    return msg.SerializeToString()


def write_bare(
    path: Path,
    events: list[Event],
    schemas: dict[str, tuple[str, str, bytes]],
    encodings: dict[str, str],
    metadata: dict[str, str],
) -> None:
    """The bare `mcap` Writer on the trial's objects, serialised the plain way (`plain_*`)."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start()
        writer.add_metadata("trial", metadata)
        channels: dict[str, int] = {}

        def add(topic: str, log_time: int, data: bytes) -> None:
            channel = channels.get(topic)
            if channel is None:
                name, encoding, schema_data = schemas[topic]
                schema_id = writer.register_schema(name=name, encoding=encoding, data=schema_data)
                channel = channels[topic] = writer.register_channel(topic, encodings[topic], schema_id)
            writer.add_message(channel, log_time, data, log_time)

        for kind, t, item in events:
            if kind == "joint_state":
                add(schema.JOINT_STATES_TOPIC, t, plain_joint_state(item))
            elif kind == "end_effector":
                add(schema.TF_TOPIC, t, plain_transforms(schema.END_EFFECTOR_FRAME, item[0], item[1], t))
            elif kind == "frame":
                add(f"/execution/{FILM_VIEW}/image", t, plain_frame(FILM_VIEW, item, t))
            elif kind == "observation":
                for topic, data in plain_observation(item):
                    add(topic, t, data)
            elif kind == "json":
                add(item[0], t, json.dumps(item[1]).encode())
        writer.finish()


def messages_by_topic(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Each topic's (log time, message) in write order; JSON parsed, protobuf as its bytes."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            data = json.loads(message.data) if channel.message_encoding == "json" else bytes(message.data)
            out.setdefault(channel.topic, []).append((message.log_time, data))
    return out


def check_same_messages(toolkit_path: Path, bare_path: Path) -> None:
    """Raise AssertionError unless both files hold the same messages per topic (like for like)."""
    ours, bare = messages_by_topic(toolkit_path), messages_by_topic(bare_path)
    assert sorted(ours) == sorted(bare), (sorted(ours), sorted(bare))
    for topic, messages in ours.items():
        assert messages == bare[topic], f"{topic}: TrialWriter and the plain serialisation differ"


# ---- the file layer alone, on TrialWriter's bytes ------------------------------------------------


@dataclass(frozen=True)
class Serialised:
    metadata: dict[str, str]
    schemas: dict[str, tuple[str, str, bytes]]  # topic -> (name, encoding, data)
    encodings: dict[str, str]
    messages: list[tuple[str, int, int, bytes]]  # topic, log time, publish time, data

    @property
    def payload_bytes(self) -> int:
        return sum(len(m[3]) for m in self.messages)


def serialised(path: Path) -> Serialised:
    """The messages of a TrialWriter file as bytes, in log-time order, with their schemas."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas, encodings = {}, {}
        for channel in summary.channels.values():
            sch = summary.schemas[channel.schema_id]
            schemas[channel.topic] = (sch.name, sch.encoding, bytes(sch.data))
            encodings[channel.topic] = channel.message_encoding
        messages = [
            (c.topic, m.log_time, m.publish_time, bytes(m.data)) for _, c, m in reader.iter_messages()
        ]
    return Serialised(open_trial(path).metadata, schemas, encodings, messages)


def write_bare_bytes(path: Path, data: Serialised) -> None:
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start()
        writer.add_metadata("trial", data.metadata)
        channels: dict[str, int] = {}
        for topic, log_time, publish_time, payload in data.messages:
            channel = channels.get(topic)
            if channel is None:
                name, encoding, schema_data = data.schemas[topic]
                schema_id = writer.register_schema(name=name, encoding=encoding, data=schema_data)
                channel = channels[topic] = writer.register_channel(topic, data.encodings[topic], schema_id)
            writer.add_message(channel, log_time, payload, publish_time)
        writer.finish()


def write_file_layer(path: Path, data: Serialised) -> None:
    """TrialWriter's file layer alone (`ChunkedMcap`: small topics in chunks of their own) on the bytes."""
    from toolkit.recording.writer import ChunkedMcap

    bulk_schemas = (schema.RAW_IMAGE, schema.COMPRESSED_IMAGE)
    with open(path, "wb") as f:
        out = ChunkedMcap(f, chunk_size=DEFAULT_CHUNK_SIZE)
        out.add_metadata("trial", data.metadata)
        channels: dict[str, tuple[int, bool]] = {}
        flushed_ns = data.messages[0][1]
        for topic, log_time, publish_time, payload in data.messages:
            if log_time - flushed_ns >= 1_000_000_000:
                out.flush()  # once a second of trial time, as TrialWriter in a real-time trial
                flushed_ns = log_time
            if topic not in channels:
                name, encoding, schema_data = data.schemas[topic]
                channel = out.register_channel(
                    topic, data.encodings[topic], out.schema_id(name, encoding, schema_data)
                )
                channels[topic] = (channel, name in bulk_schemas)
            channel, bulk = channels[topic]
            out.add(channel, log_time, payload, publish_time_ns=publish_time, bulk=bulk)
        out.finish()


def plain_serialisation_s(work: Workload) -> dict[str, float]:
    """Seconds of the plain serialisation alone (what of `bare`'s time is not the MCAP writer)."""
    out = {}
    start = time.perf_counter()
    for js in work.joint_states:
        plain_joint_state(js)
    out["joint_states_json"] = time.perf_counter() - start
    start = time.perf_counter()
    for t, rgb in work.film:
        plain_frame(FILM_VIEW, rgb, t)
    out["film_jpeg"] = time.perf_counter() - start
    start = time.perf_counter()
    for obs in work.observations:
        plain_observation(obs)
    out["observations"] = time.perf_counter() - start
    start = time.perf_counter()
    for t, position, quat in work.poses:
        plain_transforms(schema.END_EFFECTOR_FRAME, position, quat, t)
    out["end_effector_tf"] = time.perf_counter() - start
    return out


def timed(fn: Callable[[], None]) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of one call."""
    start, start_cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - start, time.process_time() - start_cpu


def topics_read(path: Path, topics: list[str]) -> tuple[float, int]:
    """Seconds to read `topics` (undecoded), and the compressed bytes of the chunks that hold them."""
    from mcap.reader import make_reader

    log = open_trial(path)
    start = time.perf_counter()
    n = sum(1 for _ in log.messages(topics, decode=False))
    elapsed = time.perf_counter() - start
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and n > 0
    ids = {c.id for c in summary.channels.values() if c.topic in topics}
    touched = sum(c.compressed_size for c in summary.chunk_indexes if ids & set(c.message_index_offsets))
    return elapsed, touched


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=7)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    work = make_workload(args.seed)
    names = ("toolkit", "bare", "bare_bytes", "file_layer")
    with tempfile.TemporaryDirectory(prefix="bench_recording_") as tmp:
        paths = {name: Path(tmp) / f"{name}.mcap" for name in names}
        write_toolkit(paths["toolkit"], work.events)  # warms up, and gives the schemas and the bytes
        data = serialised(paths["toolkit"])
        runs: dict[str, Callable[[], None]] = {
            "toolkit": lambda: write_toolkit(paths["toolkit"], work.events),
            "bare": lambda: write_bare(
                paths["bare"], work.events, data.schemas, data.encodings, data.metadata
            ),
            "bare_bytes": lambda: write_bare_bytes(paths["bare_bytes"], data),
            "file_layer": lambda: write_file_layer(paths["file_layer"], data),
        }
        for name in names[1:]:
            runs[name]()  # warm-up
        check_same_messages(paths["toolkit"], paths["bare"])
        check_same_messages(paths["toolkit"], paths["file_layer"])
        times: dict[str, list[float]] = {name: [] for name in runs}
        cpu_times: dict[str, list[float]] = {name: [] for name in runs}
        serialisation: dict[str, list[float]] = {}
        for rep in range(args.reps):
            for name in names if rep % 2 == 0 else reversed(names):
                wall_s, cpu_s = timed(runs[name])
                times[name].append(wall_s)
                cpu_times[name].append(cpu_s)
            for part, seconds in plain_serialisation_s(work).items():
                serialisation.setdefault(part, []).append(seconds)
        image_schemas = (schema.RAW_IMAGE, schema.COMPRESSED_IMAGE)
        groups = {"small_topics": [t for t in data.schemas if data.schemas[t][0] not in image_schemas]}
        groups["trial_json"] = [t for t in groups["small_topics"] if t in schema.JSON_SCHEMAS]
        groups["trial_json"].remove(schema.JOINT_STATES_TOPIC)
        reads: dict[str, dict[str, list[tuple[float, int]]]] = {
            g: {"toolkit": [], "bare": []} for g in groups
        }
        for _ in range(args.reps):
            for group, topics in groups.items():
                for name in ("toolkit", "bare"):
                    reads[group][name].append(topics_read(paths[name], topics))
        sizes = {name: p.stat().st_size for name, p in paths.items()}
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu_times.items()}
    ser = {k: statistics.median(v) for k, v in serialisation.items()}
    mb = data.payload_bytes / 1e6
    ratio = med["bare"] / med["toolkit"]
    ratio_file_layer = med["bare_bytes"] / med["file_layer"]
    ratio_cpu = med_cpu["bare"] / med_cpu["toolkit"]
    ratio_file_layer_cpu = med_cpu["bare_bytes"] / med_cpu["file_layer"]
    read = {
        group: {
            "topics": groups[group],
            "median_s": {k: statistics.median(t for t, _ in v) for k, v in by_writer.items()},
            "compressed_bytes_touched": {k: v[0][1] for k, v in by_writer.items()},
        }
        for group, by_writer in reads.items()
    }
    result = {
        "workload": {
            "views": 4,
            "resolution": [640, 480],
            "execution_frames": len(work.film),
            "film_resolution": [320, 240],
            "jpeg_quality": JPEG_QUALITY,
            "joint_states": len(work.joint_states),
            "end_effector_poses": len(work.poses),
            "json_messages": len(work.json),
            "messages": len(data.messages),
            "serialised_message_mb": mb,
            "chunk_size": DEFAULT_CHUNK_SIZE,
            "compression": "zstd",
        },
        "comparisons": {
            "toolkit_vs_bare": (
                "like for like: both from the same Python objects, the same messages, schemas, channels, "
                "compression and chunk size; TrialWriter (checks, depth quantisation, protobuf + JSON, "
                "JPEG, small topics in chunks of their own, flushed once a second) vs the bare mcap "
                "Writer fed by plain serialisation (json.dumps of the same payload dicts, protobuf "
                "SerializeToString of the same foxglove messages, cv2.imencode JPEG at the same quality, "
                "np.rint(depth_m * 1000) to uint16 mm), chunks by size only"
            ),
            "file_layer_vs_bare_bytes": (
                "the file layer alone: ChunkedMcap (with the once-a-second flushes) vs the bare mcap "
                "Writer, both handed the bytes TrialWriter produced"
            ),
            "same_messages_checked": True,
        },
        "reps": args.reps,
        "order": "the four writers interleaved, order alternating per repetition",
        "median_s": med,
        "cpu_median_s": med_cpu,
        "plain_serialisation_median_s": ser,
        "write_mb_per_s": {k: mb / v for k, v in med.items()},
        "throughput_ratio_toolkit_vs_bare": ratio,
        "throughput_ratio_file_layer_vs_bare_bytes": ratio_file_layer,
        "cpu_throughput_ratio_toolkit_vs_bare": ratio_cpu,
        "cpu_throughput_ratio_file_layer_vs_bare_bytes": ratio_file_layer_cpu,
        "target": ">= 0.8 (toolkit vs bare, like for like)",
        "bytes": sizes,
        "default_trial_bytes": sizes["toolkit"],
        "budget_bytes": BUDGET_BYTES,
        "read": read,
    }
    path = write_result("recording", result, "mcap", "zstandard", "protobuf", "opencv-python-headless")
    print(
        f"write, median of {args.reps}: "
        + "  ".join(f"{k} {v * 1e3:.1f} ms ({mb / v:.0f} MB/s)" for k, v in med.items())
        + f"  ({mb:.1f} MB of serialised messages)"
    )
    print(
        f"throughput ratio toolkit/bare, like for like: {ratio:.3f} (target >= 0.8); "
        f"in CPU time {ratio_cpu:.3f}"
    )
    print(
        f"throughput ratio file layer/bare on the same bytes: {ratio_file_layer:.3f}; "
        f"in CPU time {ratio_file_layer_cpu:.3f}"
    )
    print("  plain serialisation alone: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in ser.items()))
    print(f"default trial: {sizes['toolkit'] / 1e6:.2f} MB (budget {BUDGET_BYTES / 1e6:.0f} MB)")
    for group, r in read.items():
        t, b = r["median_s"], r["compressed_bytes_touched"]
        print(
            f"reading {group} ({len(r['topics'])} topics): toolkit {t['toolkit'] * 1e3:.1f} ms, "
            f"{b['toolkit'] / 1e3:.0f} kB of chunks; bare {t['bare'] * 1e3:.1f} ms, {b['bare'] / 1e3:.0f} kB"
        )
    print(f"-> {path}")


if __name__ == "__main__":
    main()
