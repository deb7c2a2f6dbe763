"""Trial recording schema v1: one MCAP file per trial, what every topic holds.

A trial (naming or manipulation) is one MCAP file with zstd-compressed
chunks, written in log-time order (`TrialWriter`). Time is nanoseconds
since the epoch: each message's log time (and publish time, the same) is the
instant it describes, e.g. an image's capture time. Frames: `world` (metres,
table top z = 0), `camera_{view}` (OpenCV convention: x right, y down,
z forward) and `end_effector` (the hand's site between the fingers).

Camera topics, one set per view (front, back, left, right), all at the
observation's `time_ns` and in the `camera_{view}` frame:

- `/camera/{view}/rgb` foxglove.RawImage, encoding `rgb8`, lossless.
- `/camera/{view}/depth` foxglove.RawImage, encoding `16UC1`: little-endian
  uint16 millimetres along the optical axis, 0 = no reading. Depth is kept
  in whole millimetres: trials quantise depth with `quantise_depth_m` before
  any model sees it, so what a replay reads (`mm / 1000` as float32) equals
  what the models saw, bit for bit.
- `/camera/{view}/calibration` foxglove.CameraCalibration: width, height,
  K, P = [K | 0], R = identity, distortion `plumb_bob` with zeros. K follows
  the schema's own (ROS / OpenCV) convention, pixel centres at integer
  coordinates, so its cx, cy are the toolkit's `Intrinsics.cx - 0.5`,
  `cy - 0.5` (the toolkit puts pixel centres at +0.5); the reader adds the
  half pixel back. (Rerun's importer copies K as it is while Rerun puts
  pixel centres at +0.5, so Rerun draws projections half a pixel off.)
- `/camera/{view}/pose` JSON: the exact `world_from_camera` 4x4 (row major).
  `/tf` carries the same pose as a quaternion for viewers; a quaternion does
  not give the matrix back bit for bit, and replays must see the same
  extrinsics as the live trial did, so the reader takes this one.

Transforms:

- `/tf` foxglove.FrameTransforms: `world` -> `camera_{view}` with every
  camera observation; `world` -> `end_effector` during execution.
  Translation in metres, rotation a unit quaternion (x, y, z, w); the
  transform is the child's pose in the parent frame (parent_from_child).

Execution film:

- `/execution/{view}/image` foxglove.CompressedImage, format `jpeg`: frames
  filmed while the robot moves (smaller than the observations, lossy).

JSON topics (message encoding `json`, schema encoding `jsonschema`; every
payload is an object; any time inside a payload is `{"sec", "nsec"}`,
because JavaScript readers round nanosecond integers; the writer refuses
integers beyond 2**53 and NaN). Keys listed are required, the rest is the
trial's:

- `/trial/instruction` `text`: the instruction as given.
- `/imdetr/prediction` `view`, `instruction_class`, `phrases`: I-MDETR's
  output on one view (`Prediction.to_dict()` plus the view).
- `/matcher/scores` `view`: the few-shot matcher's scores on one view.
- `/memory/events` `event`: a change to or query of the memory of names.
- `/robot/joint_states` `stamp`, `names`, `positions`, `velocities`
  (radians / metres and their rates): fully specified here.
- `/trial/outcome` `success` (bool), `reason` (str); `executed` (bool)
  says whether the robot moved. Exactly one, the last message of a trial.
  `success` is null in a trial nobody has judged (one imported from a real
  robot's ROS 2 bag: no physics judged it; its verdict comes from people).
- `/ground_truth` `scene_id`: the simulator's truth, for the judge only;
  imported trials (metadata `origin` = `ros2_bag`) have none.

Other JSON topics may be added by a trial; they get a permissive object
schema. Metadata record `trial` (str -> str): `schema_version`, `trial_id`,
`run_id`, `kind` (naming | manipulation), `condition` (without_naming |
with_naming), `instruction_id`, `toolkit_version`, `git_commit`; optional
JSON-valued `scene_spec`, `checkpoints` (name -> sha256), `seeds`, and any
other string the caller passes (`recovered` = "true" in a salvaged file;
`origin` = "ros2_bag" with `bag_path`, `bag_sha256` in an imported one).
Attachments are named files such as `pipeline.toml`.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from toolkit.perception.observation import depth_from_millimetres, depth_to_millimetres

SCHEMA_VERSION = 1
METADATA_NAME = "trial"
PROFILE = ""

REQUIRED_METADATA_KEYS = (
    "schema_version",
    "trial_id",
    "run_id",
    "kind",
    "condition",
    "instruction_id",
    "toolkit_version",
    "git_commit",
)
JSON_METADATA_KEYS = ("scene_spec", "checkpoints", "seeds")
KINDS = ("naming", "manipulation")
CONDITIONS = ("without_naming", "with_naming")

WORLD_FRAME = "world"
END_EFFECTOR_FRAME = "end_effector"

RGB_ENCODING = "rgb8"
DEPTH_ENCODING = "16UC1"
JPEG_FORMAT = "jpeg"
DISTORTION_MODEL = "plumb_bob"
DEPTH_MM_PER_M = 1000

TF_TOPIC = "/tf"
INSTRUCTION_TOPIC = "/trial/instruction"
PREDICTION_TOPIC = "/imdetr/prediction"
SCORES_TOPIC = "/matcher/scores"
MEMORY_TOPIC = "/memory/events"
JOINT_STATES_TOPIC = "/robot/joint_states"
OUTCOME_TOPIC = "/trial/outcome"
GROUND_TRUTH_TOPIC = "/ground_truth"
# Metadata `origin` of trials imported from ROS 2 bags (toolkit.ros2): no simulator, no truth.
IMPORTED_ORIGIN = "ros2_bag"

# Foxglove protobuf schema names.
RAW_IMAGE = "foxglove.RawImage"
COMPRESSED_IMAGE = "foxglove.CompressedImage"
CAMERA_CALIBRATION = "foxglove.CameraCalibration"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"

# JavaScript numbers hold integers exactly up to here.
MAX_SAFE_INTEGER = 2**53


def camera_frame(view: str) -> str:
    return f"camera_{view}"


def rgb_topic(view: str) -> str:
    return f"/camera/{view}/rgb"


def depth_topic(view: str) -> str:
    return f"/camera/{view}/depth"


def calibration_topic(view: str) -> str:
    return f"/camera/{view}/calibration"


def pose_topic(view: str) -> str:
    return f"/camera/{view}/pose"


def execution_topic(view: str) -> str:
    return f"/execution/{view}/image"


def camera_topic_parts(topic: str) -> tuple[str, str] | None:
    """(view, part) for `/camera/{view}/{part}` (part rgb, depth, calibration, pose), else None."""
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "" and parts[1] == "camera" and parts[3] in _CAMERA_PARTS:
        return parts[2], parts[3]
    return None


def execution_view(topic: str) -> str | None:
    """The view of an `/execution/{view}/image` topic, else None."""
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "" and parts[1] == "execution" and parts[3] == "image":
        return parts[2]
    return None


_CAMERA_PARTS = ("rgb", "depth", "calibration", "pose")


# ---- JSON schemas -------------------------------------------------------------------------------

_STAMP = {
    "type": "object",
    "description": "Time since the epoch: whole seconds and nanoseconds (JavaScript-safe).",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}


def _object_schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
        "additionalProperties": True,
    }


JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    INSTRUCTION_TOPIC: _object_schema(
        "nametk.TrialInstruction", "The instruction given to the robot.", {"text": {"type": "string"}}
    ),
    PREDICTION_TOPIC: _object_schema(
        "nametk.ImdetrPrediction",
        "I-MDETR's output on one view: Prediction.to_dict() plus the view.",
        {
            "view": {"type": "string"},
            "instruction_class": {"type": "string"},
            "phrases": {"type": "array", "items": {"type": "object"}},
        },
    ),
    SCORES_TOPIC: _object_schema(
        "nametk.MatcherScores", "The few-shot matcher's scores on one view.", {"view": {"type": "string"}}
    ),
    MEMORY_TOPIC: _object_schema(
        "nametk.MemoryEvent",
        "A change to, or query of, the memory of named objects.",
        {"event": {"type": "string"}},
    ),
    JOINT_STATES_TOPIC: _object_schema(
        "nametk.JointStates",
        "The robot's joints at one instant: arm joints then fingers (radians, metres; rates per second).",
        {
            "stamp": _STAMP,
            "names": {"type": "array", "items": {"type": "string"}},
            "positions": {"type": "array", "items": {"type": "number"}},
            "velocities": {"type": "array", "items": {"type": "number"}},
        },
    ),
    OUTCOME_TOPIC: _object_schema(
        "nametk.TrialOutcome",
        "How the trial ended; `executed` (bool, optional) says whether the robot moved; `success` is null "
        "when nobody has judged the trial (imported from a ROS 2 bag).",
        {"success": {"type": ["boolean", "null"]}, "reason": {"type": "string"}},
    ),
    GROUND_TRUTH_TOPIC: _object_schema(
        "nametk.GroundTruth", "The simulator's truth for the judge.", {"scene_id": {"type": "string"}}
    ),
}

POSE_SCHEMA = _object_schema(
    "nametk.CameraPose",
    "The camera's exact world_from_camera 4x4 (row major, OpenCV camera axes).",
    {
        "stamp": _STAMP,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "world_from_camera": {
            "type": "array",
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
            "minItems": 4,
            "maxItems": 4,
        },
    },
)


def json_schema(topic: str) -> dict[str, Any]:
    """The JSON schema of a JSON topic (a permissive object schema for topics schema v1 does not name)."""
    if topic in JSON_SCHEMAS:
        return JSON_SCHEMAS[topic]
    parts = camera_topic_parts(topic)
    if parts is not None and parts[1] == "pose":
        return POSE_SCHEMA
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": f"nametk.Extra{topic.replace('/', '.')}",
        "type": "object",
    }


def required_keys(topic: str) -> tuple[str, ...]:
    return tuple(json_schema(topic).get("required", ()))


# ---- time stamps ---------------------------------------------------------------------------------


def stamp(time_ns: int) -> dict[str, int]:
    """`{"sec", "nsec"}` for a time in nanoseconds since the epoch (the form JSON payloads use)."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def time_ns_from_stamp(value: dict[str, int]) -> int:
    return int(value["sec"]) * 1_000_000_000 + int(value["nsec"])


# ---- depth ---------------------------------------------------------------------------------------


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """uint16 millimetres from metres, rounded to the nearest mm; NaN, infinite, negative or beyond
    65.535 m become 0 (no reading). The one definition is the camera's,
    `toolkit.perception.observation.depth_to_millimetres`."""
    return depth_to_millimetres(depth_m)


def depth_from_mm(depth_mm: np.ndarray) -> np.ndarray:
    """float32 metres from uint16 millimetres (0 stays 0, no reading)."""
    return depth_from_millimetres(np.asarray(depth_mm))


def quantise_depth_m(depth_m: np.ndarray) -> np.ndarray:
    """Depth (H, W) in metres rounded to whole millimetres, float32: exactly what a recording keeps.

    Trials quantise depth before any model sees it (`toolkit.perception.observation.quantised`
    does it for an Observation, with the same functions), so that a replay of the recording gives
    the models the same values bit for bit; applying it twice changes nothing.
    """
    return depth_from_mm(depth_to_mm(depth_m))


# ---- rotations -----------------------------------------------------------------------------------


def quat_xyzw_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q, dtype=np.float64)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def rotation_from_quat_xyzw(quat_xyzw: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (x, y, z, w); normalised first."""
    x, y, z, w = np.asarray(quat_xyzw, dtype=np.float64) / np.linalg.norm(quat_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()
