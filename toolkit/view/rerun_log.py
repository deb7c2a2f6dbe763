"""One trial recording (MCAP, read through `toolkit.recording.reader`) as Rerun archetypes.

`read_header` names a trial from its file (metadata, instruction, outcome: small topics only,
no image is decompressed); `log_trial` streams the file into a `rerun.RecordingStream` the
caller opened and connected. Entity paths are listed in `toolkit/view/entities.py`.

Choices, and why:

- **Time.** Every archetype is logged at its message's log time on the `log_time` timeline
  (a timestamp: the trial's clock, ns since the epoch) and on `trial_time` (the same instant as
  a duration since the trial's first message, so trials line up when compared). The simulator's
  truth is recorded once, at the end of a trial; its boxes are logged at the time of each view's
  first observation, which is the scene they describe.
- **Cameras.** `world/camera/{view}` carries the exact `world_from_camera` from
  `/camera/{view}/pose` (translation + 3x3, not /tf's quaternion) and a Pinhole with
  `image_from_camera` = the toolkit's K unchanged: `Intrinsics` puts pixel centres at +0.5, and
  so does Rerun (its 2D space has the image's corner at (0, 0) and a pixel's centre at +0.5, as
  its maintainers confirm in rerun-io/rerun#3896; the principal point `Pinhole` derives from a
  resolution alone is resolution / 2). Rerun stores the pose and K as float32. The MCAP's
  CameraCalibration stores K in the ROS convention (cx - 0.5); the reader adds the half pixel
  back, so nothing is shifted here. Boxes are pixel xyxy in the same space: the 2D views and the
  3D scene line up.
- **Images.** RGB as a lossless PNG (OpenCV, compression level 1: ~12 ms and ~140 KB for
  640x480, against ~800 KB raw); depth as the recorded uint16 millimetres in a DepthImage with
  meter = 1000 (exact: the recording keeps whole mm); the execution film passes its JPEG bytes
  through unchanged (a second, undecoded read of those topics: decoding and re-encoding ~110
  frames a trial cost ~0.1 s).
- **Point cloud.** Each observation's depth back-projected into the world frame with
  `toolkit.sim.cameras.backproject` (the one definition), every `point_stride`-th pixel in both
  directions (4 by default: 19,200 points for 640x480), coloured from the RGB, no-reading
  pixels dropped.
- **Time series.** Joint states and the end effector's /tf are gathered while streaming and sent
  as columns at the end of the trial (`send_columns`): a few hundred rows, kept per trial only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import RecordingError
from toolkit.recording import schema
from toolkit.view import entities, text

if TYPE_CHECKING:
    import rerun as rr

    from toolkit.recording.reader import TrialLog, TrialMessage
    from toolkit.sim.cameras import Intrinsics


DEFAULT_POINT_STRIDE = 4
EVENT_COLOURS = {"matcher": (240, 190, 20), "memory": (60, 190, 80)}
TRUTH_ROLES = (("src_index", "src"), ("dst_index", "dst"), ("named_index", "object_to_be_named"))
END_EFFECTOR_AXIS_M = 0.08


@dataclass(frozen=True)
class TrialHeader:
    """What names a trial's recording and lays out its blueprint, from the file itself.

    `views`: the views with an rgb topic; `model_view`: the view the instruction was written for
    (the one I-MDETR and the matcher used in a manipulation trial); `outcome`: the
    `/trial/outcome` payload, None for a trial that did not finish.
    """

    trial_id: str
    run_id: str
    kind: str
    condition: str
    instruction_id: str
    views: tuple[str, ...]
    model_view: str
    instruction: str
    outcome: dict[str, Any] | None
    start_time_ns: int

    @property
    def outcome_label(self) -> str:
        if self.outcome is None:
            return "no outcome"
        if self.outcome.get("success"):
            return "success"
        reason = self.outcome.get("reason") or "no reason"
        return f"failed: {reason}"

    @property
    def label(self) -> str:
        """The recording's name: trial id, condition and outcome."""
        return f"{self.trial_id} · {self.condition} · {self.outcome_label}"


def read_header(trial: TrialLog) -> TrialHeader:
    """The header of an opened trial (reads only its small topics); RecordingError, naming the file,
    when its instruction or outcome is not a JSON object."""
    md = trial.metadata
    counts = trial.topic_counts()
    instruction = trial.json_messages(schema.INSTRUCTION_TOPIC) if schema.INSTRUCTION_TOPIC in counts else []
    outcomes = trial.json_messages(schema.OUTCOME_TOPIC) if schema.OUTCOME_TOPIC in counts else []
    for topic, payloads in ((schema.INSTRUCTION_TOPIC, instruction), (schema.OUTCOME_TOPIC, outcomes)):
        if not all(isinstance(p, dict) for p in payloads):
            raise RecordingError(f"{trial.path}: a {topic} message is not a JSON object")
    views = tuple(trial.views())
    first = instruction[0] if instruction else {}
    model_view = str(first.get("view") or (views[0] if views else ""))
    return TrialHeader(
        trial_id=md.get("trial_id", trial.path.stem),
        run_id=md.get("run_id", ""),
        kind=md.get("kind", "?"),
        condition=md.get("condition", "?"),
        instruction_id=md.get("instruction_id", ""),
        views=views,
        # A view the file has no images of cannot lead the layout.
        model_view=model_view if model_view in views or not views else views[0],
        instruction=str(first.get("text", "")),
        outcome=outcomes[-1] if outcomes else None,
        start_time_ns=trial.start_time_ns,
    )


@dataclass(frozen=True)
class LoggedTrial:
    """What `log_trial` sent: messages read from the file and observations logged."""

    messages: int
    observations: int


def log_trial(
    rec: rr.RecordingStream,
    trial: TrialLog,
    header: TrialHeader,
    *,
    point_stride: int = DEFAULT_POINT_STRIDE,
) -> LoggedTrial:
    """Stream one trial into `rec` (already connected to its sink); see the module docstring.

    Raises RecordingError (naming the file) when the file cannot be read or a message does not have
    its topic's shape; what was logged before the error stays in `rec`.
    """
    if point_stride < 1:
        raise ValueError(f"point_stride must be at least 1, got {point_stride}")
    # The SDK's own `log_time` (wall clock at the call) and `log_tick` say when this conversion
    # ran, not when the robot saw anything; our `log_time` is the recording's.
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    logger = _TrialLogger(rec, trial, header, point_stride=point_stride)
    logger.log_static()
    film = [t for t in trial.topic_counts() if schema.execution_view(t) is not None]
    wanted = [t for t in trial.topic_counts() if t not in film]
    n = 0
    for topics, decode, handle in ((wanted, True, logger.message), (film, False, logger.film_frame)):
        for msg in trial.messages(topics, decode=decode):
            try:
                handle(msg)
            except _payload_errors() as exc:
                raise RecordingError(
                    f"{trial.path}: cannot show the {msg.topic} message at {msg.log_time_ns} ns: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc
            n += 1
    logger.finish()
    return LoggedTrial(messages=n, observations=logger.observations)


class _TrialLogger:
    """The per-trial state of `log_trial`: pending observation parts, prediction texts, series."""

    def __init__(self, rec: rr.RecordingStream, trial: TrialLog, header: TrialHeader, *, point_stride: int):
        self.rec = rec
        self.trial = trial
        self.header = header
        self.point_stride = point_stride
        self.t0_ns = header.start_time_ns
        self.observations = 0
        self.first_seen_ns: dict[str, int] = {}
        self.parts: dict[str, dict[str, Any]] = {}
        self.tf_views: set[str] = {
            v for v in header.views if schema.pose_topic(v) not in trial.topic_counts()
        }
        self.predictions: list[str] = []
        self.truth: dict[str, Any] | None = None
        self.joints: list[tuple[int, list[str], list[float], list[float]]] = []
        self.end_effector: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.film: dict[str, list[tuple[int, bytes, str]]] = {}

    # ---- time -----------------------------------------------------------------------------------

    def at(self, time_ns: int) -> None:
        self.rec.set_time(entities.LOG_TIME, timestamp=np.datetime64(int(time_ns), "ns"))
        self.rec.set_time(entities.TRIAL_TIME, duration=np.timedelta64(int(time_ns) - self.t0_ns, "ns"))

    def time_columns(self, times_ns: list[int]) -> list[rr.TimeColumn]:
        import rerun as rr

        t = np.asarray(times_ns, dtype=np.int64)
        return [
            rr.TimeColumn(entities.LOG_TIME, timestamp=t.astype("datetime64[ns]")),
            rr.TimeColumn(entities.TRIAL_TIME, duration=(t - self.t0_ns).astype("timedelta64[ns]")),
        ]

    # ---- static ---------------------------------------------------------------------------------

    def log_static(self) -> None:
        import rerun as rr

        self.rec.log(entities.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(entities.END_EFFECTOR, rr.TransformAxes3D(END_EFFECTOR_AXIS_M), static=True)
        self.rec.log(
            entities.SUMMARY,
            rr.TextDocument(
                text.summary_markdown(self.header, self.trial.metadata), media_type=rr.MediaType.MARKDOWN
            ),
            static=True,
        )

    # ---- messages -------------------------------------------------------------------------------

    def message(self, msg: TrialMessage) -> None:
        parts = schema.camera_topic_parts(msg.topic)
        if parts is not None:
            self.camera_part(parts[0], parts[1], msg)
        elif msg.topic == schema.TF_TOPIC:
            self.transforms(msg)
        elif msg.topic == schema.JOINT_STATES_TOPIC:
            d = msg.data
            self.joints.append(
                (msg.log_time_ns, list(d["names"]), list(d["positions"]), list(d["velocities"]))
            )
        elif msg.topic == schema.INSTRUCTION_TOPIC:
            self.text(msg.log_time_ns, entities.INSTRUCTION, text.instruction_markdown(msg.data, self.header))
        elif msg.topic == schema.PREDICTION_TOPIC:
            self.prediction(msg)
        elif msg.topic == schema.SCORES_TOPIC:
            self.matcher(msg)
        elif msg.topic == schema.MEMORY_TOPIC:
            self.event(msg.log_time_ns, "memory", text.memory_line(msg.data))
        elif msg.topic == schema.OUTCOME_TOPIC:
            self.text(msg.log_time_ns, entities.OUTCOME, text.outcome_markdown(msg.data))
        elif msg.topic == schema.GROUND_TRUTH_TOPIC:
            self.truth = msg.data  # logged at the views' first observations, in finish()

    def camera_part(self, view: str, part: str, msg: TrialMessage) -> None:
        import rerun as rr

        self.at(msg.log_time_ns)
        path = entities.camera(view)
        got = self.parts.setdefault(view, {})
        if part == "rgb":
            if view in self.first_seen_ns:
                # A second look: the previous prediction's boxes belong to the previous image.
                self.rec.log(entities.predicted_boxes(view), rr.Clear(recursive=False))
                self.rec.log(entities.proposal_boxes(view), rr.Clear(recursive=False))
            self.first_seen_ns.setdefault(view, msg.log_time_ns)
            self.rec.log(entities.rgb(view), rr.EncodedImage(contents=_png(msg.data), media_type="image/png"))
        elif part == "depth":
            depth_mm = schema.depth_to_mm(msg.data)
            self.rec.log(entities.depth(view), rr.DepthImage(depth_mm, meter=float(schema.DEPTH_MM_PER_M)))
        elif part == "calibration":
            intr: Intrinsics = msg.data
            self.rec.log(
                path,
                rr.Pinhole(
                    image_from_camera=intr.matrix(),
                    resolution=[intr.width, intr.height],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=0.1,
                ),
            )
        elif part == "pose":
            pose = np.asarray(msg.data["world_from_camera"], dtype=np.float64)
            self.camera_pose(view, pose)
            got["pose"] = pose
            self.maybe_points(view, msg.log_time_ns)
            return
        got[part] = msg.data
        self.maybe_points(view, msg.log_time_ns)

    def camera_pose(self, view: str, world_from_camera: np.ndarray) -> None:
        import rerun as rr

        self.rec.log(
            entities.camera(view),
            rr.Transform3D(translation=world_from_camera[:3, 3], mat3x3=world_from_camera[:3, :3]),
        )

    def maybe_points(self, view: str, time_ns: int) -> None:
        """Log the point cloud once a view's rgb, depth, calibration and pose have all arrived."""
        import rerun as rr

        got = self.parts[view]
        if not {"rgb", "depth", "calibration", "pose"} <= got.keys():
            return
        self.parts[view] = {}
        self.observations += 1
        positions, colours = world_points(
            got["depth"], got["calibration"], got["pose"], got["rgb"], stride=self.point_stride
        )
        self.at(time_ns)
        self.rec.log(entities.points(view), rr.Points3D(positions, colors=colours, radii=0.002))

    def transforms(self, msg: TrialMessage) -> None:
        for tf in msg.data:
            if tf.parent_frame_id != schema.WORLD_FRAME:
                continue
            if tf.child_frame_id == schema.END_EFFECTOR_FRAME:
                self.end_effector.append((msg.log_time_ns, tf.translation_m, tf.quat_xyzw))
                continue
            # Files without the exact pose topic (not written by TrialWriter): the pose from /tf.
            view = tf.child_frame_id.removeprefix("camera_")
            if view in self.tf_views:
                pose = np.eye(4)
                pose[:3, :3] = schema.rotation_from_quat_xyzw(tf.quat_xyzw)
                pose[:3, 3] = tf.translation_m
                self.at(msg.log_time_ns)
                self.camera_pose(view, pose)
                self.parts.setdefault(view, {})["pose"] = pose
                self.maybe_points(view, msg.log_time_ns)

    def prediction(self, msg: TrialMessage) -> None:
        import rerun as rr

        from toolkit.model.predict_command import PROPOSAL_COLOUR, TYPE_COLOURS

        d = msg.data
        view = str(d.get("view", self.header.model_view))
        self.at(msg.log_time_ns)
        boxes, labels, colours = [], [], []
        for phrase in d.get("phrases", []):
            box = phrase.get("box_xyxy")
            if box is None:
                continue
            entity_type = str(phrase.get("entity_type", ""))
            boxes.append(box)
            labels.append(f"{entity_type} '{phrase.get('text', '')}' {float(phrase.get('score', 0.0)):.2f}")
            colours.append(TYPE_COLOURS.get(entity_type, PROPOSAL_COLOUR))
        if boxes:
            self.rec.log(
                entities.predicted_boxes(view),
                _boxes(boxes, labels, colours, show_labels=True, draw_order=30.0),
            )
        else:
            self.rec.log(entities.predicted_boxes(view), rr.Clear(recursive=False))
        proposals = d.get("proposals_xyxy") or []
        if proposals:
            self.rec.log(
                entities.proposal_boxes(view),
                _boxes(
                    proposals,
                    [f"#{i}" for i in range(len(proposals))],
                    PROPOSAL_COLOUR,
                    show_labels=False,
                    draw_order=10.0,
                ),
            )
        self.predictions.insert(0, text.prediction_markdown(d, view))
        self.text(msg.log_time_ns, entities.IMDETR, "\n\n".join(self.predictions))

    def matcher(self, msg: TrialMessage) -> None:
        import rerun as rr

        d = msg.data
        role = str(d.get("role") or d.get("name") or "scores")
        scores = [float(s) for s in d.get("scores", [])]
        self.at(msg.log_time_ns)
        if scores:
            path = entities.matcher_plot(role)
            # Scores are per candidate: the proposals the matcher could crop (all of them, in older files).
            candidates = d.get("candidates") or list(range(len(scores)))
            self.rec.log(path, rr.SeriesPoints(names=[f"proposal {i}" for i in candidates]))
            self.rec.log(path, rr.Scalars(scores))
        self.event(msg.log_time_ns, "matcher", text.matcher_line(d, role))

    def event(self, time_ns: int, source: str, line: str) -> None:
        import rerun as rr

        self.at(time_ns)
        self.rec.log(entities.EVENTS, rr.TextLog(line, level=source, color=EVENT_COLOURS.get(source)))

    def text(self, time_ns: int, path: str, markdown: str) -> None:
        import rerun as rr

        self.at(time_ns)
        self.rec.log(path, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))

    def film_frame(self, msg: TrialMessage) -> None:
        from toolkit.recording.writer import proto_class

        image = proto_class(schema.COMPRESSED_IMAGE)()
        image.ParseFromString(msg.data)
        view = schema.execution_view(msg.topic) or "?"
        self.film.setdefault(view, []).append((msg.log_time_ns, bytes(image.data), f"image/{image.format}"))

    # ---- the end --------------------------------------------------------------------------------

    def finish(self) -> None:
        import rerun as rr

        if self.truth is not None:
            self.log_truth(self.truth)
        if self.joints:
            names = [name.split(":")[-1] for name in self.joints[0][1]]
            times = [t for t, *_ in self.joints]
            for path, column in ((entities.JOINT_POSITIONS, 2), (entities.JOINT_VELOCITIES, 3)):
                values = np.asarray([row[column] for row in self.joints], dtype=np.float64)
                self.rec.log(path, rr.SeriesLines(names=names), static=True)
                self.rec.send_columns(
                    path, indexes=self.time_columns(times), columns=rr.Scalars.columns(scalars=values)
                )
        if self.end_effector:
            times = [t for t, *_ in self.end_effector]
            self.rec.send_columns(
                entities.END_EFFECTOR,
                indexes=self.time_columns(times),
                columns=rr.Transform3D.columns(
                    translation=np.stack([p for _, p, _ in self.end_effector]),
                    quaternion=np.stack([q for _, _, q in self.end_effector]),
                ),
            )
        for view, frames in self.film.items():
            self.rec.send_columns(
                entities.execution(view),
                indexes=self.time_columns([t for t, _, _ in frames]),
                columns=rr.EncodedImage.columns(
                    blob=[b for _, b, _ in frames], media_type=[m for *_, m in frames]
                ),
            )

    def log_truth(self, truth: dict[str, Any]) -> None:
        """The intended objects' true boxes in every observed view, at the view's first observation."""

        from toolkit.model.predict_command import TYPE_COLOURS

        instruction = truth.get("instruction") or {}
        roles = [
            (instruction.get(key), role) for key, role in TRUTH_ROLES if instruction.get(key) is not None
        ]
        for view, objects in (truth.get("views") or {}).items():
            if view not in self.first_seen_ns:
                continue
            by_index = {o.get("index"): o for o in objects}
            boxes, labels, colours = [], [], []
            for index, role in roles:
                obj = by_index.get(index)
                if obj is None or obj.get("box_xyxy") is None:
                    continue  # not visible in this view
                boxes.append(obj["box_xyxy"])
                labels.append(f"truth {role}: {obj.get('catalog_id', index)}")
                colours.append(TYPE_COLOURS.get(role, (255, 255, 255)))
            if boxes:
                self.at(self.first_seen_ns[view])
                self.rec.log(
                    entities.truth_boxes(view),
                    _boxes(boxes, labels, colours, show_labels=True, draw_order=20.0, radii=0.5),
                )


def _payload_errors() -> tuple[type[BaseException], ...]:
    """What a payload that does not have the schema's shape raises here (missing keys, wrong types,
    a protobuf message that does not parse)."""
    from google.protobuf.message import DecodeError

    return (KeyError, TypeError, ValueError, IndexError, AttributeError, DecodeError)


def world_points(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    world_from_camera: np.ndarray,
    rgb: np.ndarray,
    *,
    stride: int = DEFAULT_POINT_STRIDE,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) in the world frame, metres, and their colours (N, 3) uint8, from every `stride`-th
    pixel of a depth image (H, W) in metres (0 = no reading, dropped)."""
    from toolkit.sim.cameras import backproject

    world = backproject(depth_m, intrinsics, world_from_camera)[::stride, ::stride]
    colours = np.asarray(rgb)[::stride, ::stride]
    keep = np.isfinite(world).all(axis=-1)
    return world[keep].astype(np.float32), colours[keep]


def _png(rgb: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert ok, "OpenCV encodes any (H, W, 3) uint8 image as PNG"
    return buf.tobytes()


def _boxes(
    boxes: Any,
    labels: list[str],
    colours: Any,
    *,
    show_labels: bool,
    draw_order: float,
    radii: float | None = None,
) -> rr.Boxes2D:
    """Pixel xyxy boxes as Rerun's Boxes2D, labelled and coloured (one definition for all of a trial's)."""
    import rerun as rr

    return rr.Boxes2D(
        array=np.asarray(boxes, dtype=np.float32),
        array_format=rr.Box2DFormat.XYXY,
        labels=labels,
        colors=colours,
        radii=radii,
        show_labels=show_labels,
        draw_order=draw_order,
    )
