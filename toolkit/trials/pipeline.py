"""Pipeline files: what `nametk run` runs, as typed, validated records.

A pipeline file is TOML with these tables (every key optional unless said;
`pipelines/demo.toml` and `pipelines/paper_sim.toml` are worked examples):

    [eval_set]      path = "data/eval"              an eval set made by `nametk data eval-set`
                    or seed / scenes / per_scene     make one inside the run folder
                    scene_limit = 0                  only the first k table scenes (0: all)
                    per_scene_limit = 0              only the first k instructions of a scene
    [conditions]    run = ["without_naming", "with_naming"]
    [models]        imdetr = "shipped" | a checkpoint folder
                    matcher = "shipped" | a checkpoint folder
    [naming]        views = 4                        views memorised per named object (1-4)
    [manipulation]  match_rule = "most_matched"      the paper's rule: the best candidate
                                | "threshold"        stop with "not found" below the matcher's threshold
                    match_scorer = "cosine+colour"   the highest cosine similarity to a memorised
                                                     view, less the distance in table-relative colour
                                                     (matcher/colour.py): the best on look-alikes
                                | "svm"              the paper's: an SVM per candidate (matching.py);
                                                     the paper's protocol files pin it
                                | "cosine" | "svm+colour"
                    pick_attempts = 2
    [recording]     enabled = true, execution_hz = 5.0, execution_width = 320,
                    execution_height = 240, jpeg_quality = 90
    [run]           seed = 0, workers = 2
                    executor = "process" | "ray"     the executor (`nametk run --executor` overrides it)
                    ray_address = ""                 with ray: the cluster's head HOST:PORT ("" starts
                                                     a local Ray)

Relative paths are relative to the working directory. Every problem is a
`ConfigError` that names the file, the table and the key, raised before any
trial runs.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.errors import ConfigError
from toolkit.executor import Backend
from toolkit.tables import record_from_table

CONDITIONS = ("without_naming", "with_naming")
MATCH_RULES = ("most_matched", "threshold")
# As toolkit.matcher.matching.SCORERS (tested), without importing numpy.
MATCH_SCORERS = ("svm", "cosine", "svm+colour", "cosine+colour")
SHIPPED = "shipped"


@dataclass(frozen=True)
class EvalSetSource:
    """An existing eval set (`path`), or the recipe of one made inside the run folder."""

    path: str = ""
    seed: int = 0
    scenes: int = 20
    per_scene: int = 15
    scene_limit: int = 0
    per_scene_limit: int = 0

    def __post_init__(self) -> None:
        for name in ("scenes", "per_scene"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("seed", "scene_limit", "per_scene_limit"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be non-negative, got {getattr(self, name)}")


@dataclass(frozen=True)
class Conditions:
    run: tuple[str, ...] = CONDITIONS

    def __post_init__(self) -> None:
        bad = [c for c in self.run if c not in CONDITIONS]
        if bad or not self.run:
            raise ConfigError(f"run must list conditions among {', '.join(CONDITIONS)}, got {list(self.run)}")


@dataclass(frozen=True)
class Models:
    imdetr: str = SHIPPED
    matcher: str = SHIPPED


@dataclass(frozen=True)
class Naming:
    views: int = 4

    def __post_init__(self) -> None:
        if not 1 <= self.views <= 4:
            raise ConfigError(f"views must be 1-4 (the cameras of a naming scene), got {self.views}")


@dataclass(frozen=True)
class Manipulation:
    match_rule: str = "most_matched"
    match_scorer: str = "cosine+colour"
    pick_attempts: int = 2

    def __post_init__(self) -> None:
        if self.match_rule not in MATCH_RULES:
            raise ConfigError(f"match_rule must be one of {', '.join(MATCH_RULES)}, got {self.match_rule!r}")
        if self.match_scorer not in MATCH_SCORERS:
            raise ConfigError(f"match_scorer must be one of {', '.join(MATCH_SCORERS)}, "
                              f"got {self.match_scorer!r}")
        if self.pick_attempts < 1:
            raise ConfigError(f"pick_attempts must be at least 1, got {self.pick_attempts}")


@dataclass(frozen=True)
class Recording:
    enabled: bool = True
    execution_hz: float = 5.0
    execution_width: int = 320
    execution_height: int = 240
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        if not 0 < self.execution_hz <= 60:
            raise ConfigError(f"execution_hz must be in (0, 60], got {self.execution_hz}")
        if not (16 <= self.execution_width <= 640 and 16 <= self.execution_height <= 480):
            raise ConfigError(
                f"execution frames must be 16-640 x 16-480 px, got "
                f"{self.execution_width}x{self.execution_height}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be 1-100, got {self.jpeg_quality}")


@dataclass(frozen=True)
class RunSettings:
    seed: int = 0
    workers: int = 2
    executor: str = "process"
    ray_address: str = ""

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"workers must be at least 1, got {self.workers}")
        Backend(self.executor, self.ray_address)  # raises ConfigError for a bad pair

    @property
    def backend(self) -> Backend:
        return Backend(self.executor, self.ray_address)


@dataclass(frozen=True)
class Pipeline:
    """A whole pipeline file; `source` is the file's path and `text` its bytes (recorded with each trial)."""

    eval_set: EvalSetSource = field(default_factory=EvalSetSource)
    conditions: Conditions = field(default_factory=Conditions)
    models: Models = field(default_factory=Models)
    naming: Naming = field(default_factory=Naming)
    manipulation: Manipulation = field(default_factory=Manipulation)
    recording: Recording = field(default_factory=Recording)
    run: RunSettings = field(default_factory=RunSettings)
    source: str = ""
    text: str = ""

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out.pop("text")
        return out


_TABLES: dict[str, type] = {
    "eval_set": EvalSetSource,
    "conditions": Conditions,
    "models": Models,
    "naming": Naming,
    "manipulation": Manipulation,
    "recording": Recording,
    "run": RunSettings,
}


def parse_pipeline(text: str, *, source: str) -> Pipeline:
    """A pipeline from TOML text; ConfigError names `source`, the table and the key."""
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
    tables: dict[str, Any] = {
        name: record_from_table(cls, raw.get(name, {}), where=f"{source} [{name}]")
        for name, cls in _TABLES.items()
    }
    return Pipeline(**tables, source=source, text=text)


def load_pipeline(path: Path) -> Pipeline:
    """Read and validate a pipeline file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read pipeline file {path}: {exc.strerror or exc}") from exc
    return parse_pipeline(text, source=str(path))
