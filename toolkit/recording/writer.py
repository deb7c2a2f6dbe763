"""Writing one trial to MCAP (schema v1, see schema.py): `TrialWriter`.

Two choices shape the file:

- **Small topics live in chunks of their own.** Images go straight into
  the MCAP writer's chunks; everything else (JSON, calibrations, /tf) is
  held back and written as a separate chunk at each flush. A reader that
  asks for small topics only then decompresses none of the image chunks
  (the indexed reader skips chunks that hold none of the topics asked
  for): reading `/trial/outcome` from a default trial touches ~1% of the
  bytes (bench/bench_recording.py measures it). The price: chunks of the
  two kinds overlap in time. The indexed reader merges them in log-time
  order; a plain stream reader sees each topic in order, topics of the
  two kinds interleaved per flush.
- **Flushed every `flush_interval_s` of wall time** (default 1 s): the
  chunk in progress is finished, the held-back small topics written, and
  the file flushed to the OS, on the next write or, when the trial is
  busy elsewhere, from a background thread. A process killed with SIGKILL
  thus loses at most about the last second (`recover` salvages the rest).
  The file is written in place, not renamed at the end, for that reason.
  Data reaches the OS, not the disk: a power cut can lose more (no fsync).
- **No dearer per message than serialising by hand.** Beyond the plain
  serialisation a user would write (protobuf `SerializeToString`, JPEG,
  depth to uint16 mm, `json.dumps`), TrialWriter adds only its checks, and
  keeps them cheap: payloads of known structure (joint states, camera
  poses) are encoded directly with no walk over them; NaN is refused by the
  encoder itself (`allow_nan=False`) or by the repr of the floats; only
  trial-defined JSON payloads are looked at for integers past 2**53, and the
  exact walk runs only when the encoded text holds a 16-digit integer token.
  bench/bench_recording.py measures it against the bare `mcap` writer fed
  that plain serialisation of the same objects.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any

import numpy as np

import toolkit
from toolkit.errors import RecordingError
from toolkit.recording import schema

if TYPE_CHECKING:
    from google.protobuf.message import Message as ProtoMessage

    from toolkit.perception.observation import Observation
    from toolkit.sim.cameras import Intrinsics
    from toolkit.sim.robot import JointState

log = logging.getLogger(__name__)

DEFAULT_CHUNK_SIZE = 1024 * 1024
# An integer token of 16 digits or more (2**53 has 16): a digit run neither preceded by a digit or
# `.` nor followed by a digit, `.` or an exponent. Python writes every float with a `.` or an
# exponent (1e16 and beyond with an exponent), so floats never match, however many digits their
# mantissa has; digits inside strings may, and the exact check that follows clears them.
_LONG_INTEGER = re.compile(r"(?<![\d.])\d{16,}(?![\d.eE])")
# Whether a depth image is whole millimetres is checked on every this-many rows (see observation()).
_DEPTH_CHECK_ROW_STEP = 8
_TIME_TYPES = (int, np.integer)
_PROTO_CLASSES = {
    schema.RAW_IMAGE: ("RawImage_pb2", "RawImage"),
    schema.COMPRESSED_IMAGE: ("CompressedImage_pb2", "CompressedImage"),
    schema.CAMERA_CALIBRATION: ("CameraCalibration_pb2", "CameraCalibration"),
    schema.FRAME_TRANSFORMS: ("FrameTransforms_pb2", "FrameTransforms"),
}


def proto_class(schema_name: str) -> Any:
    """The foxglove_schemas_protobuf message class of a schema name such as `foxglove.RawImage`."""
    import importlib

    module, name = _PROTO_CLASSES[schema_name]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{module}"), name)


class ChunkedMcap:
    """An `mcap.writer.Writer` whose small topics are written in chunks of their own.

    `add(..., bulk=True)` goes to the writer's chunk in progress (finished by
    size, `chunk_size`); `bulk=False` is held until `flush()`, which finishes
    the bulk chunk, then writes the held messages as one chunk, then flushes
    the stream. Channels and schemas are registered once per topic. Not
    thread-safe on its own: `TrialWriter` holds a lock around it.
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=schema.PROFILE, library=f"naming-toolkit/{toolkit.__version__}")
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._held: list[tuple[int, int, int, bytes, int]] = []
        self._held_bytes = 0
        self._chunk_size = chunk_size
        self.pending = False

    def schema_id(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[key]

    def channel_id(self, topic: str) -> int | None:
        return self._channels.get(topic)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = self._writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=schema_id
        )
        self._channels[topic] = channel
        self._sequence[channel] = 0
        return channel

    def add(
        self,
        channel_id: int,
        log_time_ns: int,
        data: bytes,
        *,
        publish_time_ns: int,
        bulk: bool,
        sequence: int | None = None,
    ) -> None:
        """One message; `sequence` defaults to a per-channel counter from 1."""
        self._sequence[channel_id] += 1
        if sequence is None:
            sequence = self._sequence[channel_id]
        self.pending = True
        if bulk:
            self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence)
            return
        self._held.append((channel_id, log_time_ns, publish_time_ns, data, sequence))
        self._held_bytes += len(data)
        if self._held_bytes > self._chunk_size:
            self.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def add_attachment(self, name: str, media_type: str, data: bytes, *, time_ns: int) -> None:
        self._writer.add_attachment(
            create_time=time_ns, log_time=time_ns, name=name, media_type=media_type, data=data
        )

    def flush(self) -> None:
        self._writer.flush()
        if self._held:
            for channel_id, log_time_ns, publish_time_ns, data, sequence in self._held:
                self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence)
            self._held.clear()
            self._held_bytes = 0
            self._writer.flush()
        self.pending = False

    def finish(self) -> None:
        """Write what is held, the summary and the footer (does not close the stream)."""
        self.flush()
        self._writer.finish()


class TrialWriter:
    """One trial's MCAP file (schema v1), written in log-time order; a context manager.

    `metadata` (str -> str) becomes the `trial` metadata record, written first
    so that even a killed trial keeps it: the keys of
    `schema.REQUIRED_METADATA_KEYS` except `schema_version` (the writer sets
    it) and `toolkit_version` (defaults to this toolkit's); the optional
    `scene_spec`, `checkpoints` and `seeds` must be JSON text.
    `attachments` are (name, media_type, bytes), e.g. ("pipeline.toml",
    "application/toml", ...). The file at `path` must not exist unless
    `overwrite`. Every write takes a time in nanoseconds since the epoch; a
    time earlier than the last one written raises RecordingError (equal is
    fine). `jpeg_quality` (1-100) is for the execution film. Closing twice is
    harmless; leaving the `with` block on an exception still finishes the
    file (without an outcome, `verify` reports the trial as unfinished);
    `abort()` instead leaves it unfinished, as a killed process would.
    Thread-safe; a daemon thread flushes while the caller is busy elsewhere.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, str],
        attachments: Iterable[tuple[str, str, bytes]] = (),
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = 1.0,
        jpeg_quality: int = 90,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        if not 1 <= jpeg_quality <= 100:
            raise RecordingError(f"{self.path}: jpeg_quality must be 1-100, got {jpeg_quality}")
        if flush_interval_s <= 0:
            raise RecordingError(f"{self.path}: flush_interval_s must be positive, got {flush_interval_s}")
        self.metadata = trial_metadata(metadata, where=str(self.path))
        attachment_list = [(str(n), str(t), bytes(d)) for n, t, d in attachments]
        if self.path.exists() and not overwrite:
            raise RecordingError(f"{self.path} already exists (pass overwrite=True to replace it)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._jpeg_quality = jpeg_quality
        self._flush_interval_s = flush_interval_s
        self._last_time_ns = -1
        self._warned_depth = False
        self._names_json: dict[tuple[str, ...], str] = {}
        self._pb: dict[str, Any] = {
            name: proto_class(name) for name in _PROTO_CLASSES
        }  # once, not per message
        self._closed = False
        self._lock = threading.Lock()
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        try:
            self._mcap = ChunkedMcap(self._file, chunk_size=chunk_size)
            self._mcap.add_metadata(schema.METADATA_NAME, self.metadata)
            now_ns = time.time_ns()
            for name, media_type, data in attachment_list:
                self._mcap.add_attachment(name, media_type, data, time_ns=now_ns)
            self._file.flush()
        except BaseException:
            self._file.close()
            raise
        self._last_flush = time.monotonic()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name=f"flush {self.path.name}", daemon=True)
        self._flusher.start()

    # ---- writes ------------------------------------------------------------------------------

    def observation(self, obs: Observation) -> None:
        """One camera image: rgb, depth (whole mm), calibration, exact pose and /tf, all at obs.time_ns."""
        rgb = np.asarray(obs.rgb)
        depth = np.asarray(obs.depth_m)
        view = obs.view
        where = f"{self.path}: observation of view {view!r}"
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise RecordingError(f"{where}: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise RecordingError(f"{where}: depth {depth.shape} does not match rgb {rgb.shape[:2]}")
        intr = obs.intrinsics
        if (intr.height, intr.width) != rgb.shape[:2]:
            raise RecordingError(
                f"{where}: intrinsics are {intr.width}x{intr.height}, the image {rgb.shape[1]}x{rgb.shape[0]}"
            )
        pose = np.asarray(obs.world_from_camera, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise RecordingError(f"{where}: world_from_camera must be a finite 4x4, got shape {pose.shape}")
        depth_mm = schema.depth_to_mm(depth)
        # Advice only (the file keeps whole mm either way), so checked on every 8th row: depth that
        # was never quantised differs from whole mm almost everywhere, and 1/8 of the work finds it.
        rows = slice(None, None, _DEPTH_CHECK_ROW_STEP)
        if not self._warned_depth and not np.array_equal(schema.depth_from_mm(depth_mm[rows]), depth[rows]):
            self._warned_depth = True
            log.warning(
                "%s: depth is not quantised to whole mm; the recording keeps quantise_depth_m(depth), "
                "so a replay will not see what the models saw",
                where,
            )
        t = obs.time_ns
        frame = schema.camera_frame(view)
        with self._lock:
            self._check_time(t)
            self._proto(
                schema.rgb_topic(view), self._raw_image(frame, t, rgb, schema.RGB_ENCODING, 3), t, True
            )
            self._proto(
                schema.depth_topic(view),
                self._raw_image(frame, t, depth_mm, schema.DEPTH_ENCODING, 2),
                t,
                True,
            )
            self._proto(schema.calibration_topic(view), self._calibration(frame, t, intr), t, False)
            pose_payload = {
                "stamp": schema.stamp(t),
                "parent_frame_id": schema.WORLD_FRAME,
                "child_frame_id": frame,
                "world_from_camera": pose.tolist(),
            }
            # Known structure, finite floats (checked above) and a stamp: one encoder call, no checks.
            self._add_json_bytes(schema.pose_topic(view), _ENCODER.encode(pose_payload).encode(), t)
            quat = schema.quat_xyzw_from_rotation(pose[:3, :3])
            self._proto(schema.TF_TOPIC, self._transforms(frame, pose[:3, 3], quat, t), t, False)
            self._maybe_flush()

    def json(self, topic: str, payload: Mapping[str, Any], time_ns: int) -> None:
        """One JSON message (an object) on `topic`; numpy scalars and arrays are turned into numbers
        and lists. Topics of schema v1 must carry their required keys (schema.required_keys)."""
        if schema.camera_topic_parts(topic) or schema.execution_view(topic) or topic == schema.TF_TOPIC:
            raise RecordingError(f"{self.path}: {topic} is not a JSON topic")
        if not topic.startswith("/"):
            raise RecordingError(f"{self.path}: topic {topic!r} must start with '/'")
        with self._lock:
            self._check_time(time_ns)
            self._json(topic, payload, time_ns)
            self._maybe_flush()

    def execution_frame(self, view: str, rgb: np.ndarray, time_ns: int) -> None:
        """One frame (H, W, 3) uint8 RGB filmed during execution, stored as JPEG."""
        import cv2

        image = np.asarray(rgb)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise RecordingError(
                f"{self.path}: execution frame of {view!r} must be (H, W, 3) uint8, "
                f"got {image.shape} {image.dtype}"
            )
        ok, jpeg = cv2.imencode(
            ".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality]
        )
        if not ok:
            raise RecordingError(f"{self.path}: JPEG encoding of an execution frame of {view!r} failed")
        msg = self._pb[schema.COMPRESSED_IMAGE](
            frame_id=schema.camera_frame(view), data=jpeg.tobytes(), format=schema.JPEG_FORMAT
        )
        _set_stamp(msg, time_ns)
        with self._lock:
            self._check_time(time_ns)
            self._proto(schema.execution_topic(view), msg, time_ns, True)
            self._maybe_flush()

    def end_effector(self, position_m: np.ndarray, quat_xyzw: np.ndarray, time_ns: int) -> None:
        """The hand's pose in the world: /tf world -> end_effector (metres, unit quaternion x, y, z, w)."""
        position = np.asarray(position_m, dtype=np.float64)
        quat = np.asarray(quat_xyzw, dtype=np.float64)
        if position.shape != (3,) or quat.shape != (4,):
            raise RecordingError(
                f"{self.path}: end_effector takes a (3,) position and (4,) quaternion, "
                f"got {position.shape} and {quat.shape}"
            )
        with self._lock:
            self._check_time(time_ns)
            msg = self._transforms(schema.END_EFFECTOR_FRAME, position, quat, time_ns)
            self._proto(schema.TF_TOPIC, msg, time_ns, False)
            self._maybe_flush()

    def joint_state(self, js: JointState) -> None:
        """One `/robot/joint_states` message at js.time_ns."""
        if not len(js.names) == len(js.positions) == len(js.velocities):
            raise RecordingError(
                f"{self.path}: joint state has {len(js.names)} names, {len(js.positions)} positions, "
                f"{len(js.velocities)} velocities"
            )
        names = self._names_json.get(js.names)
        if names is None:
            names = self._names_json[js.names] = json.dumps(list(js.names), separators=(",", ":"))
        # The structure is known, so the bytes are built directly, compact: float() makes every value
        # a JSON number (numpy scalars included) and a float's repr is a JSON number but for nan and
        # inf, the only reprs with an "n". Formatting the 18 floats is most of the cost, as it is in
        # json.dumps of the payload dict (~15% slower than this; an encoder call per list is slower
        # still); no integer can be past 2**53 here, so none is looked for.
        try:
            positions = ",".join(map(float.__repr__, map(float, js.positions)))
            velocities = ",".join(map(float.__repr__, map(float, js.velocities)))
        except (TypeError, ValueError) as exc:
            raise RecordingError(
                f"{self.path}: joint state at {js.time_ns} ns is not numbers ({exc})"
            ) from exc
        if "n" in positions or "n" in velocities:
            raise RecordingError(f"{self.path}: joint state at {js.time_ns} ns is not finite")
        sec, nsec = divmod(int(js.time_ns), 1_000_000_000)
        data = (
            f'{{"stamp":{{"sec":{sec},"nsec":{nsec}}},"names":{names},'
            f'"positions":[{positions}],"velocities":[{velocities}]}}'
        ).encode()
        with self._lock:
            self._check_time(js.time_ns)
            self._add_json_bytes(schema.JOINT_STATES_TOPIC, data, js.time_ns)
            self._maybe_flush()

    # ---- lifecycle ---------------------------------------------------------------------------

    def flush(self) -> None:
        """Write everything so far to the file now (also done every flush_interval_s)."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and close it; closing twice is harmless."""
        self._end(finish=True)

    def abort(self) -> None:
        """Write out what was written and close the file *without* finishing it: it stays as a killed
        trial leaves it (no summary, no footer; `open_trial` refuses it, `recover` salvages it), for
        a trial that failed and must be flagged as interrupted. Harmless after close()."""
        self._end(finish=False)

    def _end(self, *, finish: bool) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._flusher.join()
        try:
            if finish:
                self._mcap.finish()
            else:
                self._mcap.flush()
        finally:
            self._file.close()

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ---- internals ---------------------------------------------------------------------------

    def _check_time(self, time_ns: int) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the writer is closed")
        if not isinstance(time_ns, _TIME_TYPES) or time_ns < 0:
            raise RecordingError(f"{self.path}: times are non-negative integer ns, got {time_ns!r}")
        if time_ns < self._last_time_ns:
            raise RecordingError(
                f"{self.path}: messages must be written in log-time order: {int(time_ns)} ns comes after "
                f"{self._last_time_ns} ns ({(self._last_time_ns - time_ns) / 1e6:.3f} ms earlier)"
            )
        self._last_time_ns = int(time_ns)

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self._flush_locked()

    def _flush_locked(self) -> None:
        self._mcap.flush()
        self._file.flush()
        self._last_flush = time.monotonic()

    def _flush_loop(self) -> None:
        wait_s = min(0.25, self._flush_interval_s / 2)
        while not self._stop.wait(wait_s):
            with self._lock:
                if self._closed:
                    return
                if self._mcap.pending and time.monotonic() - self._last_flush >= self._flush_interval_s:
                    self._flush_locked()

    def _channel(
        self, topic: str, message_encoding: str, schema_name: str, encoding: str, data: bytes
    ) -> int:
        channel = self._mcap.channel_id(topic)
        if channel is None:
            schema_id = self._mcap.schema_id(schema_name, encoding, data)
            channel = self._mcap.register_channel(topic, message_encoding, schema_id)
        return channel

    def _proto(self, topic: str, msg: ProtoMessage, time_ns: int, bulk: bool) -> None:
        channel = self._mcap.channel_id(topic)
        if channel is None:
            from mcap_protobuf.schema import build_file_descriptor_set

            name = msg.DESCRIPTOR.full_name
            fds = build_file_descriptor_set(type(msg)).SerializeToString()
            channel = self._channel(topic, "protobuf", name, "protobuf", fds)
        self._mcap.add(
            channel, int(time_ns), msg.SerializeToString(), publish_time_ns=int(time_ns), bulk=bulk
        )

    def _json(self, topic: str, payload: Mapping[str, Any], time_ns: int) -> None:
        self._add_json_bytes(topic, encode_json(payload, topic=topic, where=str(self.path)), time_ns)

    def _add_json_bytes(self, topic: str, data: bytes, time_ns: int) -> None:
        channel = self._mcap.channel_id(topic)
        if channel is None:
            topic_schema = schema.json_schema(topic)
            channel = self._channel(
                topic, "json", topic_schema["title"], "jsonschema", schema.schema_bytes(topic_schema)
            )
        self._mcap.add(channel, int(time_ns), data, publish_time_ns=int(time_ns), bulk=False)

    def _raw_image(
        self, frame: str, time_ns: int, pixels: np.ndarray, encoding: str, bytes_per_px: int
    ) -> Any:
        h, w = pixels.shape[:2]
        # One copy into bytes (none for contiguous little-endian pixels before it); protobuf wants bytes.
        data = np.ascontiguousarray(pixels.astype(pixels.dtype.newbyteorder("<"), copy=False)).tobytes()
        msg = self._pb[schema.RAW_IMAGE](
            frame_id=frame, width=w, height=h, encoding=encoding, step=w * bytes_per_px, data=data
        )
        _set_stamp(msg, time_ns)
        return msg

    def _calibration(self, frame: str, time_ns: int, intr: Intrinsics) -> Any:
        # The schema puts pixel centres at integer coordinates, the toolkit at +0.5 (schema.py).
        cx, cy = intr.cx - 0.5, intr.cy - 0.5
        msg = self._pb[schema.CAMERA_CALIBRATION](
            frame_id=frame,
            width=intr.width,
            height=intr.height,
            distortion_model=schema.DISTORTION_MODEL,
            D=[0.0] * 5,
            K=[intr.fx, 0.0, cx, 0.0, intr.fy, cy, 0.0, 0.0, 1.0],
            R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            P=[intr.fx, 0.0, cx, 0.0, 0.0, intr.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        )
        _set_stamp(msg, time_ns)
        return msg

    def _transforms(self, child: str, translation_m: np.ndarray, quat_xyzw: np.ndarray, time_ns: int) -> Any:
        """translation_m (3,) and quat_xyzw (4,) float64 arrays (the callers' checks made them so)."""
        msg = self._pb[schema.FRAME_TRANSFORMS]()
        tf = msg.transforms.add()
        _set_stamp(tf, time_ns)
        tf.parent_frame_id = schema.WORLD_FRAME
        tf.child_frame_id = child
        translation, rotation = tf.translation, tf.rotation
        translation.x, translation.y, translation.z = translation_m.tolist()
        rotation.x, rotation.y, rotation.z, rotation.w = quat_xyzw.tolist()
        return msg


def trial_metadata(metadata: Mapping[str, str], *, where: str) -> dict[str, str]:
    """The `trial` metadata record: validated, with schema_version and toolkit_version filled in."""
    out = {str(k): v for k, v in metadata.items()}
    bad = sorted(k for k, v in out.items() if not isinstance(v, str))
    if bad:
        raise RecordingError(f"{where}: metadata values must be strings; not so for {', '.join(bad)}")
    version = out.setdefault("schema_version", str(schema.SCHEMA_VERSION))
    if version != str(schema.SCHEMA_VERSION):
        raise RecordingError(
            f"{where}: this writer writes schema_version {schema.SCHEMA_VERSION}, not {version!r}"
        )
    out.setdefault("toolkit_version", toolkit.__version__)
    missing = [k for k in schema.REQUIRED_METADATA_KEYS if not out.get(k)]
    if missing:
        raise RecordingError(f"{where}: metadata lacks {', '.join(missing)}")
    if out["kind"] not in schema.KINDS:
        raise RecordingError(f"{where}: metadata kind must be one of {schema.KINDS}, got {out['kind']!r}")
    if out["condition"] not in schema.CONDITIONS:
        raise RecordingError(
            f"{where}: metadata condition must be one of {schema.CONDITIONS}, got {out['condition']!r}"
        )
    for key in schema.JSON_METADATA_KEYS:
        if key in out:
            try:
                json.loads(out[key])
            except json.JSONDecodeError as exc:
                raise RecordingError(f"{where}: metadata {key} is not JSON ({exc})") from exc
    return out


def encode_json(payload: Mapping[str, Any], *, topic: str, where: str) -> bytes:
    """A JSON payload's bytes: an object with the topic's required keys, no NaN, no integer past 2**53."""
    if not isinstance(payload, Mapping):
        raise RecordingError(f"{where}: {topic} payload must be a dict, got {type(payload).__name__}")
    missing = [k for k in schema.required_keys(topic) if k not in payload]
    if missing:
        raise RecordingError(f"{where}: {topic} payload lacks {', '.join(missing)}")
    try:
        text = _ENCODER.encode(payload)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{where}: {topic} payload is not JSON: {exc}") from exc
    if _LONG_INTEGER.search(text):  # only then can an integer be past 2**53: a rare, exact walk
        _check_safe_integers(json.loads(text), topic=topic, where=where)
    return text.encode()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_json_default)


def _check_safe_integers(value: Any, *, topic: str, where: str, path: str = "") -> None:
    if isinstance(value, bool):
        return
    if isinstance(value, int):
        if abs(value) > schema.MAX_SAFE_INTEGER:
            raise RecordingError(
                f"{where}: {topic} payload{path} = {value} is past 2**53, which JavaScript readers "
                "round; write times as schema.stamp(time_ns)"
            )
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_safe_integers(item, topic=topic, where=where, path=f"{path}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_safe_integers(item, topic=topic, where=where, path=f"{path}[{i}]")


def _set_stamp(msg: Any, time_ns: int) -> None:
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    msg.timestamp.seconds = sec
    msg.timestamp.nanos = nsec
