"""Trial recording: TrialWriter's write throughput vs the bare `mcap.writer.Writer`, and trial size.

The workload is a default trial: a rendered 6-8-object scene's 4 views at
640x480 (RGB + depth + calibration + pose), 100 execution frames of 320x240
(crops of the front view, moved a little each frame) and 100 end-effector
poses at 5 Hz, 2000 joint states at 100 Hz, and the trial's JSON messages.

- `toolkit`: TrialWriter from Python objects (it validates, quantises depth,
  serialises protobuf and JSON, encodes the JPEG frames, keeps small topics
  in chunks of their own), flushing once per second of trial time as it
  would in a trial running in real time.
- `bare`: `mcap.writer.Writer` writing the very bytes TrialWriter produced
  (read back from its file) in log-time order, same zstd compression and
  chunk size, chunks by size only.
- `file_layer`: TrialWriter's file layer (`ChunkedMcap`) on those bytes, with
  the same once-a-second flushes.

Repetitions alternate the order; figures are ratios of median times (target
>= 0.8); MB/s counts the serialised message bytes. The serialisation the
bare writer is handed (JSON numbers of the joint states, JPEG encoding,
depth to whole mm) is timed on its own. Also measured: the default trial's
bytes against the 8 MB budget, and the time and compressed chunk bytes to
read the small topics (and the trial's JSON topics alone) from TrialWriter's
file vs the bare writer's, whose chunks mix images and small topics.

    python -m bench.bench_recording --reps 7
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.perception.observation import Observation
from toolkit.recording import TrialWriter, open_trial, schema
from toolkit.recording.writer import DEFAULT_CHUNK_SIZE
from toolkit.sim.robot import JointState

BUDGET_BYTES = 8_000_000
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


@dataclass
class Workload:
    observations: list[Observation]
    film: list[tuple[int, np.ndarray]]
    joint_states: list[JointState]
    poses: list[tuple[int, np.ndarray, np.ndarray]]
    json: list[tuple[str, dict[str, Any], int]]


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
    return Workload(observations, film, joint_states, poses, [*json_messages, outcome])


def write_toolkit(path: Path, work: Workload) -> None:
    path.unlink(missing_ok=True)
    with TrialWriter(path, metadata=METADATA, chunk_size=DEFAULT_CHUNK_SIZE) as w:
        for topic, payload, t in work.json[:-1]:
            if t == T0_NS + 1:
                for obs in work.observations:
                    w.observation(obs)
            w.json(topic, payload, t)
        film = iter(work.film)
        poses = iter(work.poses)
        next_film, next_pose = next(film, None), next(poses, None)
        for i, js in enumerate(work.joint_states):
            if i % 100 == 99:
                w.flush()  # as the once-a-second flush of a trial running in real time would
            w.joint_state(js)
            if next_pose is not None and next_pose[0] == js.time_ns:
                w.end_effector(next_pose[1], next_pose[2], js.time_ns)
                next_pose = next(poses, None)
            if next_film is not None and next_film[0] == js.time_ns:
                w.execution_frame("front", next_film[1], js.time_ns)
                next_film = next(film, None)
        topic, payload, t = work.json[-1]
        w.json(topic, payload, t)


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


def write_bare(path: Path, data: Serialised) -> None:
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


def write_lanes(path: Path, data: Serialised) -> None:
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


def serialise_s(work: Workload) -> dict[str, float]:
    """Seconds of the serialisation TrialWriter does and the bare writer is handed: JSON of the joint
    states' numbers, JPEG of the film, depth to whole mm and the image copies."""
    import cv2

    out = {}
    start = time.perf_counter()
    for js in work.joint_states:
        positions = ",".join(map(float.__repr__, map(float, js.positions)))
        velocities = ",".join(map(float.__repr__, map(float, js.velocities)))
        f'{{"positions":[{positions}],"velocities":[{velocities}]}}'.encode()
    out["joint_state_json"] = time.perf_counter() - start
    start = time.perf_counter()
    for _t, frame in work.film:
        cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
    out["jpeg_encode"] = time.perf_counter() - start
    start = time.perf_counter()
    for obs in work.observations:
        obs.rgb.tobytes() + schema.depth_to_mm(obs.depth_m).tobytes()
    out["depth_mm_and_copies"] = time.perf_counter() - start
    return out


def timed(fn: Callable[[], None]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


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
    with tempfile.TemporaryDirectory(prefix="bench_recording_") as tmp:
        paths = {name: Path(tmp) / f"{name}.mcap" for name in ("toolkit", "bare", "file_layer")}
        write_toolkit(paths["toolkit"], work)  # warms up, and gives the serialised messages
        data = serialised(paths["toolkit"])
        runs: dict[str, Callable[[], None]] = {
            "toolkit": lambda: write_toolkit(paths["toolkit"], work),
            "bare": lambda: write_bare(paths["bare"], data),
            "file_layer": lambda: write_lanes(paths["file_layer"], data),
        }
        runs["bare"]()
        times: dict[str, list[float]] = {name: [] for name in runs}
        serialisation: dict[str, list[float]] = {}
        for rep in range(args.reps):
            for name in list(runs) if rep % 2 == 0 else list(reversed(runs)):
                times[name].append(timed(runs[name]))
            for part, seconds in serialise_s(work).items():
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
    ser = {k: statistics.median(v) for k, v in serialisation.items()}
    mb = data.payload_bytes / 1e6
    ratio = med["bare"] / med["toolkit"]
    ratio_file_layer = med["bare"] / med["file_layer"]
    ratio_less_serialisation = med["bare"] / (med["toolkit"] - sum(ser.values()))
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
            "joint_states": len(work.joint_states),
            "end_effector_poses": len(work.poses),
            "json_messages": len(work.json),
            "messages": len(data.messages),
            "serialised_message_mb": mb,
            "chunk_size": DEFAULT_CHUNK_SIZE,
            "compression": "zstd",
        },
        "reps": args.reps,
        "median_s": med,
        "serialisation_median_s": ser,
        "write_mb_per_s": {k: mb / v for k, v in med.items()},
        "throughput_ratio_toolkit_vs_bare": ratio,
        "throughput_ratio_file_layer_vs_bare": ratio_file_layer,
        "throughput_ratio_toolkit_less_serialisation_vs_bare": ratio_less_serialisation,
        "target": ">= 0.8 (toolkit vs bare, the same messages)",
        "bytes": sizes,
        "default_trial_bytes": sizes["toolkit"],
        "budget_bytes": BUDGET_BYTES,
        "read": read,
    }
    path = write_result("recording", result, "mcap", "zstandard", "protobuf")
    print(
        f"write, median of {args.reps}: "
        + "  ".join(f"{k} {v * 1e3:.1f} ms ({mb / v:.0f} MB/s)" for k, v in med.items())
        + f"  ({mb:.1f} MB of serialised messages)"
    )
    print(
        f"throughput ratio toolkit/bare: {ratio:.3f} (target >= 0.8); file layer alone {ratio_file_layer:.3f}"
    )
    print(
        f"  {ratio_less_serialisation:.3f} less the serialisation the bare writer is handed: "
        + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in ser.items())
    )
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
