"""The configuration of a generated dataset: a frozen dataclass, validated when built.

`pipelines/datagen.toml` holds the paper's scale (Appendix A: 10,000 scenes
of 1-10 objects, 4 views, 25 instructions each). Its top-level keys are the
fields of `DatagenConfig`; an optional `[generator]` table holds keyword
arguments of `toolkit.language.generator.GeneratorConfig`, and an optional
`[run]` table (`DatagenRun`) says how to run it: workers, executor, Ray
address, worker output. `[run]` is not part of what the dataset is, so a
dataset resumes under another executor.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.errors import ConfigError
from toolkit.executor import Backend
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.tables import record_from_table

GeneratorOptions = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class DatagenConfig:
    """What to generate. Image sizes in pixels; `views` takes the first k of front/back/left/right."""

    scenes: int = 20
    per_scene: int = 25
    seed: int = 0
    views: int = 4
    min_objects: int = 1
    max_objects: int = 10
    width: int = 640
    height: int = 480
    scenes_per_shard: int = 50
    # An object counts as visible in a view when at least this share of it shows.
    min_visible_fraction: float = 0.3
    # The visible-fraction pass (extra renders per object); off = every seen object counts as visible.
    amodal: bool = True
    generator: GeneratorOptions = ()

    def __post_init__(self) -> None:
        _positive(
            self,
            "scenes",
            "per_scene",
            "views",
            "min_objects",
            "max_objects",
            "width",
            "height",
            "scenes_per_shard",
        )
        if self.views > len(VIEW_NAMES):
            raise ConfigError(
                f"views must be at most {len(VIEW_NAMES)} ({', '.join(VIEW_NAMES)}), got {self.views}"
            )
        if self.max_objects < self.min_objects:
            raise ConfigError(f"max_objects ({self.max_objects}) is below min_objects ({self.min_objects})")
        if not 0.0 <= self.min_visible_fraction <= 1.0:
            raise ConfigError(f"min_visible_fraction must be in [0, 1], got {self.min_visible_fraction}")
        if self.seed < 0:
            raise ConfigError(f"seed must be non-negative, got {self.seed}")

    @property
    def view_names(self) -> tuple[str, ...]:
        return VIEW_NAMES[: self.views]

    @property
    def generator_options(self) -> dict[str, Any]:
        return dict(self.generator)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["generator"] = dict(self.generator)
        return out

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], *, source: str = "config") -> DatagenConfig:
        generator = raw.get("generator", {})
        if not isinstance(generator, Mapping):
            raise ConfigError(f"{source}: [generator] must be a table, got {type(generator).__name__}")
        values = {**raw, "generator": tuple(sorted(dict(generator).items()))}
        return record_from_table(cls, values, where=source, skip=("generator",))

    def replace(self, **changes: Any) -> DatagenConfig:
        """A copy with the given fields changed (None values are ignored: CLI options not given)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def _positive(config: DatagenConfig, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if value < 1:
            raise ConfigError(f"{name} must be at least 1, got {value}")


@dataclass(frozen=True)
class DatagenRun:
    """A datagen file's `[run]` table; the command line's options override each key.

    workers: 0 = one per core (or per CPU of the Ray cluster). worker_output: an fsspec URL where
    workers that do not share the output folder's file system put their scenes ("" = they write
    into the output folder).
    """

    workers: int = 0
    executor: str = "process"
    ray_address: str = ""
    worker_output: str = ""

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ConfigError(f"workers must be non-negative (0: one per core), got {self.workers}")
        Backend(self.executor, self.ray_address)  # raises ConfigError for a bad pair

    @property
    def backend(self) -> Backend:
        return Backend(self.executor, self.ray_address)


def load_datagen_file(path: Path) -> tuple[DatagenConfig, DatagenRun]:
    """Read a datagen TOML file: what to make and how to run it; ConfigError names the file and the
    problem."""
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from exc
    run = record_from_table(DatagenRun, raw.pop("run", {}), where=f"{path} [run]")
    return DatagenConfig.from_dict(raw, source=str(path)), run


def load_datagen_config(path: Path) -> DatagenConfig:
    """What a datagen TOML file makes (its `[run]` table checked, then left out)."""
    return load_datagen_file(path)[0]
