"""Where `nametk view` puts each part of a trial in a Rerun recording: entity paths and timelines.

One definition, read by the logger (`rerun_log.py`), the blueprint (`blueprint.py`) and the tests.

```
world                              ViewCoordinates RIGHT_HAND_Z_UP (static): metres, table top z = 0
world/camera/{view}                Transform3D world_from_camera (the exact pose) + Pinhole (K, resolution,
                                   camera_xyz RDF = OpenCV axes: x right, y down, z forward)
world/camera/{view}/rgb            EncodedImage (PNG, lossless: the pixels the models saw)
world/camera/{view}/depth          DepthImage, uint16 millimetres, meter = 1000
world/camera/{view}/truth          Boxes2D: the intended src/dst or named object (the simulator's truth)
world/camera/{view}/predicted      Boxes2D: I-MDETR's phrases, by entity type, labelled phrase + score
world/camera/{view}/proposals      Boxes2D: the RGB-D proposals I-MDETR was given, labelled by index
world/points/{view}                Points3D: the depth back-projected into the world frame (subsampled)
world/end_effector                 Transform3D (from /tf) + TransformAxes3D
execution/{view}                   EncodedImage: the filmed execution (JPEG, as recorded)
trial/summary                      TextDocument (static): ids, kind, condition, outcome, metadata
trial/instruction                  TextDocument: the instruction, its view
trial/imdetr                       TextDocument: I-MDETR's class, class probabilities, phrases
trial/outcome                      TextDocument: the verdict, its reason, the facts behind it
trial/events                       TextLog: matcher decisions and memory events
plots/matcher/{role}               Scalars + SeriesPoints: the matcher's score per proposal
plots/joints/position              Scalars + SeriesLines: joint positions (rad; fingers in m)
plots/joints/velocity              Scalars + SeriesLines: joint velocities
```
"""

from __future__ import annotations

# Timelines: the recording's own clock (ns since the epoch, as the MCAP log times) and the same
# instants as a duration from the trial's first message (so that trials line up with each other).
LOG_TIME = "log_time"
TRIAL_TIME = "trial_time"

WORLD = "world"
POINTS = "world/points"
END_EFFECTOR = "world/end_effector"
SUMMARY = "trial/summary"
INSTRUCTION = "trial/instruction"
IMDETR = "trial/imdetr"
OUTCOME = "trial/outcome"
EVENTS = "trial/events"
MATCHER_PLOTS = "plots/matcher"
JOINT_POSITIONS = "plots/joints/position"
JOINT_VELOCITIES = "plots/joints/velocity"


def camera(view: str) -> str:
    return f"world/camera/{view}"


def rgb(view: str) -> str:
    return f"{camera(view)}/rgb"


def depth(view: str) -> str:
    return f"{camera(view)}/depth"


def truth_boxes(view: str) -> str:
    return f"{camera(view)}/truth"


def predicted_boxes(view: str) -> str:
    return f"{camera(view)}/predicted"


def proposal_boxes(view: str) -> str:
    return f"{camera(view)}/proposals"


def points(view: str) -> str:
    return f"{POINTS}/{view}"


def execution(view: str) -> str:
    return f"execution/{view}"


def matcher_plot(role: str) -> str:
    return f"{MATCHER_PLOTS}/{role}"
