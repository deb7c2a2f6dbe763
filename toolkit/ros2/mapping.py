"""Mapping files: how a ROS 2 bag's topics become trials (`nametk logs import-ros2 --map`).

A mapping file is TOML with these tables (`pipelines/ros2_realsense.toml` and
`pipelines/ros2_paper_real_robot.toml` are worked examples):

    [bag]         ros_distro = "humble"       message definitions for types a bag does not carry
    [camera]      view = "camera"             the view name in the trial files (/camera/{view}/...)
                  color, depth                sensor_msgs/Image or CompressedImage topics (required)
                  color_info                  sensor_msgs/CameraInfo of the colour camera (required)
                  depth_info = ""             the depth camera's; "" = depth is registered to colour
                  pair_tolerance_ms = 20.0    RGB and depth further apart than this are not a pair
                  depth_unit_m = 0.001        what one count of 16UC1 depth is (RealSense z16: 1 mm)
                  distortion = "refuse"       | "ignore": treat a distorted camera as a pinhole
                  world_frame = "base_link"   the camera's pose is the tf chain from here ...
                  world_from_camera = []      ... or this fixed row-major 4x4 (OpenCV axes)
    [robot]       joints = ""                 sensor_msgs/JointState topic ("" = none)
                  tf = "/tf", tf_static = "/tf_static"   tf2_msgs/TFMessage ("" = none)
                  end_effector_frame = ""     logged as world -> end_effector when tf has it
    [instruction] topic = ""                  std_msgs/String (its receive time is the instruction's)
                  sidecar = ""                or a .csv / .jsonl of time_ns (or time_s), text[, kind]
    [trials]      split = "instruction"       one trial per instruction, up to the next one
                                | "windows"   or the time windows below (seconds from the bag's start)
                  windows = []                [[start_s, end_s], ...] for split = "windows"
                  kinds = ["manipulation"]    trial kinds in turn (naming, manipulation); a sidecar's
                                              `kind` column wins
                  condition = "with_naming"
                  max_duration_s = 0.0        cut a trial this long after it starts (0: no cut)
                  observation_delay_ms = 0.0  the observation is the pair nearest instruction + this
                  film_hz = 5.0               colour frames of the trial kept as its film (0: none)
                  procedure = ""              "paper_real_robot": the paper's Sec. IV-D protocol

Relative sidecar paths are relative to the mapping file. Every problem is a
`ConfigError` naming the file, the table and the key.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.errors import ConfigError
from toolkit.tables import record_from_table

CONDITIONS = ("without_naming", "with_naming")
KINDS = ("naming", "manipulation")
SPLITS = ("instruction", "windows")
DISTORTION = ("refuse", "ignore")
PROCEDURES = ("", "paper_real_robot")
ROS_DISTROS = ("foxy", "galactic", "humble", "iron", "jazzy", "kilted")
_VIEW = re.compile(r"^[a-z0-9_]+$")


@dataclass(frozen=True)
class BagSettings:
    ros_distro: str = "humble"

    def __post_init__(self) -> None:
        if self.ros_distro not in ROS_DISTROS:
            raise ConfigError(f"ros_distro must be one of {', '.join(ROS_DISTROS)}, got {self.ros_distro!r}")


@dataclass(frozen=True)
class CameraTopics:
    view: str = "camera"
    color: str = ""
    depth: str = ""
    color_info: str = ""
    depth_info: str = ""
    pair_tolerance_ms: float = 20.0
    depth_unit_m: float = 0.001
    distortion: str = "refuse"
    world_frame: str = "base_link"
    world_from_camera: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not _VIEW.match(self.view):
            raise ConfigError(f"view must be lower-case letters, digits or _, got {self.view!r}")
        for name in ("color", "depth", "color_info"):
            if not getattr(self, name):
                raise ConfigError(f"{name} (a topic) is required")
        if not 0 < self.pair_tolerance_ms <= 1000:
            raise ConfigError(f"pair_tolerance_ms must be in (0, 1000], got {self.pair_tolerance_ms}")
        if not 0 < self.depth_unit_m <= 1:
            raise ConfigError(f"depth_unit_m must be in (0, 1], got {self.depth_unit_m}")
        if self.distortion not in DISTORTION:
            raise ConfigError(f"distortion must be one of {', '.join(DISTORTION)}, got {self.distortion!r}")
        if self.world_from_camera and len(self.world_from_camera) != 16:
            raise ConfigError(
                f"world_from_camera must be 16 numbers (row-major 4x4), got {len(self.world_from_camera)}"
            )
        if not self.world_from_camera and not self.world_frame:
            raise ConfigError("either world_frame or world_from_camera must be given (the camera's pose)")

    @property
    def pair_tolerance_ns(self) -> int:
        return round(self.pair_tolerance_ms * 1e6)


@dataclass(frozen=True)
class RobotTopics:
    joints: str = ""
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    end_effector_frame: str = ""


@dataclass(frozen=True)
class InstructionSource:
    topic: str = ""
    sidecar: str = ""

    def __post_init__(self) -> None:
        if bool(self.topic) == bool(self.sidecar):
            raise ConfigError(
                "give exactly one of topic (std_msgs/String) or sidecar (a .csv or .jsonl file)"
            )
        if self.sidecar and Path(self.sidecar).suffix not in (".csv", ".jsonl"):
            raise ConfigError(f"sidecar must be a .csv or .jsonl file, got {self.sidecar!r}")


@dataclass(frozen=True)
class TrialSplit:
    split: str = "instruction"
    windows: tuple[Any, ...] = ()
    kinds: tuple[str, ...] = ("manipulation",)
    condition: str = "with_naming"
    max_duration_s: float = 0.0
    observation_delay_ms: float = 0.0
    film_hz: float = 5.0
    procedure: str = ""

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ConfigError(f"split must be one of {', '.join(SPLITS)}, got {self.split!r}")
        if self.split == "windows" and not self.windows:
            raise ConfigError('split = "windows" needs windows = [[start_s, end_s], ...]')
        for window in self.windows:
            if (
                not isinstance(window, list)
                or len(window) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in window)
                or not 0 <= window[0] < window[1]
            ):
                raise ConfigError(
                    f"windows must be [start_s, end_s] pairs with 0 <= start < end, got {window!r}"
                )
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise ConfigError(f"kinds must list trial kinds among {', '.join(KINDS)}, got {list(self.kinds)}")
        if self.condition not in CONDITIONS:
            raise ConfigError(f"condition must be one of {', '.join(CONDITIONS)}, got {self.condition!r}")
        if self.max_duration_s < 0 or self.film_hz < 0 or not 0 <= self.film_hz <= 60:
            raise ConfigError("max_duration_s must be >= 0 and film_hz in [0, 60]")
        if self.procedure not in PROCEDURES:
            raise ConfigError(f"procedure must be one of {PROCEDURES}, got {self.procedure!r}")
        if self.procedure == "paper_real_robot" and self.kinds != ("naming", "manipulation"):
            raise ConfigError(
                'procedure "paper_real_robot" names then manipulates: kinds = ["naming", "manipulation"]'
            )

    @property
    def windows_s(self) -> list[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in self.windows]


@dataclass(frozen=True)
class Mapping:
    """A whole mapping file; `source` is its path, `text` its content (attached to every trial)."""

    bag: BagSettings = field(default_factory=BagSettings)
    camera: CameraTopics = field(default_factory=CameraTopics)
    robot: RobotTopics = field(default_factory=RobotTopics)
    instruction: InstructionSource = field(default_factory=InstructionSource)
    trials: TrialSplit = field(default_factory=TrialSplit)
    source: str = ""
    text: str = ""

    def sidecar_path(self) -> Path | None:
        """The sidecar file, relative paths taken from the mapping file's folder."""
        if not self.instruction.sidecar:
            return None
        path = Path(self.instruction.sidecar)
        return path if path.is_absolute() else Path(self.source).parent / path


_TABLES: dict[str, type] = {
    "bag": BagSettings,
    "camera": CameraTopics,
    "robot": RobotTopics,
    "instruction": InstructionSource,
    "trials": TrialSplit,
}
_REQUIRED = ("camera", "instruction")


def parse_mapping(text: str, *, source: str) -> Mapping:
    """A mapping from TOML text; ConfigError names `source`, the table and the key."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from exc
    unknown = sorted(set(raw) - set(_TABLES))
    if unknown:
        raise ConfigError(
            f"{source}: unknown table(s) {', '.join(f'[{u}]' for u in unknown)}; "
            f"known tables: {', '.join(f'[{t}]' for t in _TABLES)}"
        )
    missing = [t for t in _REQUIRED if t not in raw]
    if missing:
        raise ConfigError(f"{source}: missing table(s) {', '.join(f'[{t}]' for t in missing)}")
    tables: dict[str, Any] = {
        name: record_from_table(cls, raw.get(name, {}), where=f"{source} [{name}]")
        for name, cls in _TABLES.items()
    }
    return Mapping(**tables, source=source, text=text)


def load_mapping(path: Path) -> Mapping:
    """Read and validate a mapping file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read mapping file {path}: {exc.strerror or exc}") from exc
    return parse_mapping(text, source=str(path))
