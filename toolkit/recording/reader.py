"""Reading trial recordings: `open_trial` (indexed, a finished file) and `stream_messages` /
`salvage` (sequential, up to the break of a truncated one).

Messages come back decoded (`decode_message`): JSON -> dict; RawImage rgb8 -> (H, W, 3)
uint8; RawImage 16UC1 -> (H, W) float32 metres; CompressedImage -> (H, W, 3)
uint8 RGB; CameraCalibration -> `Intrinsics` (pixel centres at +0.5);
FrameTransforms -> list of `Transform`. Anything else stays bytes.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import RecordingError
from toolkit.recording import schema

if TYPE_CHECKING:
    from mcap.reader import McapReader
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.summary import Summary

    from toolkit.perception.observation import Observation
    from toolkit.sim.cameras import Intrinsics

_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class TrialMessage:
    """One decoded message: times in ns since the epoch; `data` as listed in the module docstring."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: Any


@dataclass(frozen=True)
class Transform:
    """The child frame's pose in the parent frame: translation (3,) metres, quaternion (4,) x, y, z, w."""

    parent_frame_id: str
    child_frame_id: str
    translation_m: np.ndarray
    quat_xyzw: np.ndarray
    time_ns: int


@dataclass(frozen=True)
class TopicInfo:
    """One channel of a trial: its message count and first/last log times (ns; 0 when empty)."""

    topic: str
    schema_name: str
    message_encoding: str
    count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float | None:
        """Messages per second between the first and the last (None for fewer than two, or when they
        span under 0.1 s: events such as a name's two matcher queries have no rate)."""
        if self.count < 2 or self.last_ns - self.first_ns < 100_000_000:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


def _corrupt_errors() -> tuple[type[BaseException], ...]:
    from google.protobuf.message import DecodeError
    from mcap.exceptions import McapError
    from zstandard import ZstdError

    return (McapError, DecodeError, ZstdError, struct.error, ValueError, EOFError, KeyError, IndexError)


class TrialLog:
    """A finished trial recording, read through its index; see `open_trial`.

    Holds the parsed summary, the `trial` metadata and the attachments; each
    read opens the file anew, so a TrialLog holds no open file.
    """

    def __init__(
        self,
        path: Path,
        summary: Summary,
        metadata: dict[str, str],
        attachments: dict[str, bytes],
        library: str,
    ) -> None:
        self.path = path
        self.metadata = metadata
        self.attachments = attachments
        self.library = library
        self._summary = summary

    @property
    def schema_version(self) -> int:
        return int(self.metadata["schema_version"])

    @property
    def start_time_ns(self) -> int:
        stats = self._summary.statistics
        return int(stats.message_start_time) if stats else 0

    @property
    def end_time_ns(self) -> int:
        stats = self._summary.statistics
        return int(stats.message_end_time) if stats else 0

    @property
    def duration_s(self) -> float:
        return (self.end_time_ns - self.start_time_ns) / 1e9

    @property
    def message_count(self) -> int:
        return sum(self.topic_counts().values())

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic, from the summary's statistics (no message is read)."""
        stats = self._summary.statistics
        counts = dict(stats.channel_message_counts) if stats else {}
        out: dict[str, int] = {}
        for channel in self._summary.channels.values():
            out[channel.topic] = out.get(channel.topic, 0) + int(counts.get(channel.id, 0))
        return out

    def topics(self) -> list[TopicInfo]:
        """Every topic with its count and first/last log time, from the message indexes (no chunk is
        decompressed), sorted by topic."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import MessageIndex

        first: dict[int, int] = {}
        last: dict[int, int] = {}
        with open(self.path, "rb") as f:
            try:
                for chunk in self._summary.chunk_indexes:
                    for channel_id, offset in chunk.message_index_offsets.items():
                        f.seek(offset + 1 + 8)  # past the record's opcode and length
                        times = [t for t, _ in MessageIndex.read(ReadDataStream(f)).records]
                        if times:
                            first[channel_id] = min(first.get(channel_id, times[0]), min(times))
                            last[channel_id] = max(last.get(channel_id, times[0]), max(times))
            except _corrupt_errors() as exc:
                raise RecordingError(f"{self.path}: cannot read the message indexes: {exc}") from exc
        counts = self._summary.statistics.channel_message_counts if self._summary.statistics else {}
        out = []
        for channel in self._summary.channels.values():
            sch = self._summary.schemas.get(channel.schema_id)
            out.append(
                TopicInfo(
                    topic=channel.topic,
                    schema_name=sch.name if sch else "",
                    message_encoding=channel.message_encoding,
                    count=int(counts.get(channel.id, 0)),
                    first_ns=first.get(channel.id, 0),
                    last_ns=last.get(channel.id, 0),
                )
            )
        return sorted(out, key=lambda t: t.topic)

    def messages(
        self, topics: Iterable[str] | None = None, *, decode: bool = True, log_time_order: bool = True
    ) -> Iterator[TrialMessage]:
        """Messages of `topics` (all when None), decoded unless `decode` is False (then `data` is
        the message's bytes), in log-time order, or in file order with `log_time_order=False`.

        Only chunks holding one of the topics are decompressed.
        """
        wanted = None if topics is None else list(topics)
        with open(self.path, "rb") as f:
            reader = _summarised_reader(f, self._summary)
            try:
                for sch, channel, message in reader.iter_messages(
                    topics=wanted, log_time_order=log_time_order
                ):
                    data = (
                        decode_message(sch, channel, message.data, where=self.path)
                        if decode
                        else message.data
                    )
                    yield TrialMessage(channel.topic, message.log_time, message.publish_time, data)
            except _corrupt_errors() as exc:
                raise RecordingError(f"{self.path}: cannot read messages: {exc}") from exc

    def json_messages(self, topic: str) -> list[dict[str, Any]]:
        """Every payload of a JSON topic, in log-time order."""
        return [m.data for m in self.messages([topic])]

    def views(self) -> list[str]:
        """The views that have an rgb topic, in the order their channels were written."""
        seen: list[str] = []
        for channel in self._summary.channels.values():
            parts = schema.camera_topic_parts(channel.topic)
            if parts is not None and parts[1] == "rgb" and parts[0] not in seen:
                seen.append(parts[0])
        return seen

    def observations(self) -> dict[str, Observation]:
        """The first observation of each view, rebuilt exactly as written (time_ns included)."""
        out: dict[str, Observation] = {}
        for obs in self._iter_observations():
            out.setdefault(obs.view, obs)
            if len(out) == len(self.views()):
                break
        return out

    def observation_history(self) -> list[Observation]:
        """Every observation of every view, in log-time order (a trial may look again)."""
        return list(self._iter_observations())

    def _iter_observations(self) -> Iterator[Observation]:
        from toolkit.perception.observation import Observation

        views = self.views()
        present = set(self.topic_counts())
        topics = [
            t
            for v in views
            for t in (
                schema.rgb_topic(v),
                schema.depth_topic(v),
                schema.calibration_topic(v),
                schema.pose_topic(v),
            )
        ]
        # Files that lack the exact pose topic (not written by TrialWriter) give the pose from /tf.
        tf_views = {schema.camera_frame(v): v for v in views if schema.pose_topic(v) not in present}
        if tf_views:
            topics.append(schema.TF_TOPIC)
        parts: dict[str, dict[str, Any]] = {v: {} for v in views}
        for msg in self.messages(topics):
            found: list[tuple[str, str, Any]] = []
            if msg.topic == schema.TF_TOPIC:
                found = [
                    (tf_views[tf.child_frame_id], "pose", _matrix(tf))
                    for tf in msg.data
                    if tf.child_frame_id in tf_views and tf.parent_frame_id == schema.WORLD_FRAME
                ]
            else:
                view, part = schema.camera_topic_parts(msg.topic) or ("", "")
                value = msg.data
                if part == "pose":
                    value = np.asarray(msg.data["world_from_camera"], dtype=np.float64)
                found = [(view, part, value)]
            for view, part, value in found:
                got = parts[view]
                got[part] = value
                got["time"] = msg.log_time_ns
                if {"rgb", "depth", "calibration", "pose"} <= got.keys():
                    parts[view] = {}
                    yield Observation(
                        view=view,
                        rgb=got["rgb"],
                        depth_m=got["depth"],
                        intrinsics=got["calibration"],
                        world_from_camera=got["pose"],
                        time_ns=got["time"],
                    )


def _summarised_reader(stream: IO[bytes], summary: Summary) -> McapReader:
    """An indexed reader that takes the summary already parsed: mcap's own parses it again for every
    read (about 2 ms of pure Python for a trial's ~200 chunk indexes, more than reading a small topic)."""
    from mcap.reader import SeekingReader

    class KnownSummary(SeekingReader):
        def get_summary(self) -> Summary:
            return summary

    return KnownSummary(stream)


def open_trial(path: str | Path) -> TrialLog:
    """Open a finished trial recording through its index.

    Raises RecordingError, naming the file, for a missing file, one that is
    not MCAP, one cut short (no footer or summary: see `recover`), one with
    no `trial` metadata, or one written with a newer schema than this
    toolkit reads.
    """
    from mcap.reader import SeekingReader

    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            raise RecordingError(f"{p}: not an MCAP file (it does not start with the MCAP magic)")
        f.seek(max(0, size - len(_MAGIC)))
        if size < 2 * len(_MAGIC) or f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(
                f"{p}: truncated MCAP ({size} bytes, no footer): the writer did not finish it; "
                "`nametk logs recover` salvages what was written"
            )
        f.seek(0)
        reader = SeekingReader(f)
        try:
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None:
                raise RecordingError(f"{p}: MCAP without a summary section; it cannot be read by index")
            records = list(reader.iter_metadata())
            attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
        except _corrupt_errors() as exc:
            raise RecordingError(f"{p}: corrupt MCAP ({type(exc).__name__}: {exc})") from exc
    metadata = next((dict(r.metadata) for r in records if r.name == schema.METADATA_NAME), None)
    if metadata is None:
        raise RecordingError(f"{p}: no {schema.METADATA_NAME!r} metadata record: not a trial recording")
    check_schema_version(metadata, where=str(p))
    return TrialLog(p, summary, metadata, attachments, header.library)


def check_schema_version(metadata: dict[str, str], *, where: str) -> int:
    raw = metadata.get("schema_version")
    try:
        version = int(raw or "")
    except ValueError:
        raise RecordingError(f"{where}: metadata schema_version is {raw!r}, not a number") from None
    if version > schema.SCHEMA_VERSION:
        raise RecordingError(
            f"{where}: written with trial schema version {version}; this toolkit reads up to "
            f"{schema.SCHEMA_VERSION} (update naming-toolkit)"
        )
    if version < 1:
        raise RecordingError(f"{where}: metadata schema_version {version} is not a version")
    return version


# ---- decoding ------------------------------------------------------------------------------------


def decode_message(sch: Schema | None, channel: Channel, data: bytes, *, where: str | Path = "") -> Any:
    """Decode one message's bytes by its channel's encoding and schema (module docstring)."""
    try:
        if channel.message_encoding == "json":
            return json.loads(data)
        if channel.message_encoding == "protobuf" and sch is not None:
            return _decode_proto(sch.name, data, topic=channel.topic, where=where)
    except RecordingError:
        raise
    except _corrupt_errors() as exc:
        raise RecordingError(f"{where}: cannot decode a message of {channel.topic}: {exc}") from exc
    return data


def _decode_proto(name: str, data: bytes, *, topic: str, where: str | Path) -> Any:
    from toolkit.recording.writer import proto_class

    if name not in (
        schema.RAW_IMAGE,
        schema.COMPRESSED_IMAGE,
        schema.CAMERA_CALIBRATION,
        schema.FRAME_TRANSFORMS,
    ):
        return data
    msg = proto_class(name)()
    msg.ParseFromString(data)
    if name == schema.RAW_IMAGE:
        return _raw_image(msg, topic=topic, where=where)
    if name == schema.COMPRESSED_IMAGE:
        return _compressed_image(msg, topic=topic, where=where)
    if name == schema.CAMERA_CALIBRATION:
        return _intrinsics(msg)
    return [
        Transform(
            parent_frame_id=tf.parent_frame_id,
            child_frame_id=tf.child_frame_id,
            translation_m=np.array([tf.translation.x, tf.translation.y, tf.translation.z]),
            quat_xyzw=np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]),
            time_ns=tf.timestamp.seconds * 1_000_000_000 + tf.timestamp.nanos,
        )
        for tf in msg.transforms
    ]


def _raw_image(msg: Any, *, topic: str, where: str | Path) -> np.ndarray:
    formats: dict[str, tuple[np.dtype[Any], int]] = {
        schema.RGB_ENCODING: (np.dtype(np.uint8), 3),
        schema.DEPTH_ENCODING: (np.dtype("<u2"), 1),
    }
    if msg.encoding not in formats:
        raise RecordingError(f"{where}: {topic}: unsupported RawImage encoding {msg.encoding!r}")
    dtype, channels = formats[msg.encoding]
    row = msg.width * channels * dtype.itemsize
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise RecordingError(f"{where}: {topic}: RawImage data too short for {msg.width}x{msg.height}")
    rows = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    pixels = np.ascontiguousarray(rows[:, :row]).view(dtype)
    if msg.encoding == schema.DEPTH_ENCODING:
        return schema.depth_from_mm(pixels.reshape(msg.height, msg.width))
    return pixels.reshape(msg.height, msg.width, 3).copy()


def _compressed_image(msg: Any, *, topic: str, where: str | Path) -> np.ndarray:
    import cv2

    bgr = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(f"{where}: {topic}: cannot decode a {msg.format!r} CompressedImage")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _intrinsics(msg: Any) -> Intrinsics:
    from toolkit.sim.cameras import Intrinsics

    k = list(msg.K)
    return Intrinsics(
        width=int(msg.width), height=int(msg.height), fx=k[0], fy=k[4], cx=k[2] + 0.5, cy=k[5] + 0.5
    )


def _matrix(tf: Transform) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = schema.rotation_from_quat_xyzw(tf.quat_xyzw)
    out[:3, 3] = tf.translation_m
    return out


# ---- sequential reading, up to a break -----------------------------------------------------------


@dataclass
class Salvage:
    """What a sequential read found before the file ended or broke.

    `messages` in file order (per topic in log-time order); `complete` when
    the footer was reached; `stopped` says where and why it stopped otherwise.
    """

    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    stopped: str = ""

    def trial_metadata(self) -> dict[str, str] | None:
        return next((dict(r.metadata) for r in self.metadata if r.name == schema.METADATA_NAME), None)


def _stream(path: Path, found: Salvage) -> Iterator[Message]:
    """Records of a file in order, filed into `found`; messages are yielded. Stops quietly at a break."""
    from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    with open(path, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
        f.seek(0)
        count = 0
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Message):
                    if record.channel_id in found.channels:
                        count += 1
                        yield record
                elif isinstance(record, Channel):
                    found.channels[record.id] = record
                elif isinstance(record, Schema):
                    found.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    found.metadata.append(record)
                elif isinstance(record, Attachment):
                    found.attachments.append(record)
                elif isinstance(record, Footer):
                    found.complete = True
        except _corrupt_errors() as exc:
            found.stopped = f"the file breaks off after {count} messages ({type(exc).__name__})"


def salvage(path: str | Path) -> Salvage:
    """Everything readable in order before a recording ends or breaks (e.g. a killed trial)."""
    found = Salvage(Path(path))
    found.messages.extend(_stream(found.path, found))
    return found


def stream_messages(path: str | Path) -> Iterator[TrialMessage]:
    """The decoded messages of a recording in file order, up to where it breaks off (no error at the
    break: a truncated file gives what was written before it). Each topic comes in log-time order."""
    found = Salvage(Path(path))
    for message in _stream(found.path, found):
        channel = found.channels[message.channel_id]
        sch = found.schemas.get(channel.schema_id)
        yield TrialMessage(
            channel.topic,
            message.log_time,
            message.publish_time,
            decode_message(sch, channel, message.data, where=path),
        )
