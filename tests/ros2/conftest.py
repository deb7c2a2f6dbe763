"""Bags for the importer's tests, written by the tests themselves from rendered sim scenes.

A naming scene (one object alone) and a table scene (six objects including it), as in the paper's
real-robot procedure, are sampled once per session; each bag renders and streams them as a
RealSense would (see `toolkit.ros2.sim_bag`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.ros2.annotator import NAMING_TEXT, PLACE_TEXT, paper_scenes
from toolkit.ros2.sim_bag import (
    ALIGNED_DEPTH_INFO_TOPIC,
    ALIGNED_DEPTH_TOPIC,
    COLOR_INFO_TOPIC,
    COLOR_TOPIC,
    DEPTH_INFO_TOPIC,
    DEPTH_TOPIC,
    CameraLook,
    SimBagInfo,
    SimBagTrial,
    write_sim_bag,
)
from toolkit.sim.scene import SceneSpec


@pytest.fixture(scope="session")
def scenes() -> tuple[SceneSpec, SceneSpec]:
    return paper_scenes()


@pytest.fixture(scope="session")
def default_bags(
    tmp_path_factory: pytest.TempPathFactory, scenes: tuple[SceneSpec, SceneSpec]
) -> dict[str, SimBagInfo]:
    """The default RealSense-like bag (aligned 16UC1 depth, bgr8) in each storage format, written once
    and only read by the tests that take it; each is the folder `bag` of its own directory."""
    out = {}
    for storage in ("mcap", "sqlite3"):
        root = tmp_path_factory.mktemp(f"bag_{storage}")
        out[storage] = make_bag(root, scenes, storage=storage)
    return out


def paper_trials(scenes: tuple[SceneSpec, SceneSpec]) -> list[SimBagTrial]:
    alone, table = scenes
    return [SimBagTrial(alone, NAMING_TEXT, duration_s=1.0), SimBagTrial(table, PLACE_TEXT, duration_s=1.2)]


def make_bag(
    tmp: Path, scenes: tuple[SceneSpec, SceneSpec], *, name: str = "bag", **kwargs: object
) -> SimBagInfo:
    storage = str(kwargs.pop("storage", "mcap"))
    instruction_topic = bool(kwargs.pop("instruction_topic", True))
    camera = CameraLook(**kwargs)  # type: ignore[arg-type]
    return write_sim_bag(
        tmp / name, paper_trials(scenes), camera=camera, storage=storage, instruction_topic=instruction_topic
    )


def mapping_text(
    *, separate_depth: bool = False, instruction: str = 'topic = "/instruction"', **trials: str
) -> str:
    depth = (
        (DEPTH_TOPIC, DEPTH_INFO_TOPIC) if separate_depth else (ALIGNED_DEPTH_TOPIC, ALIGNED_DEPTH_INFO_TOPIC)
    )
    extra = "".join(f"{k} = {v}\n" for k, v in trials.items())
    return f"""
[camera]
view = "front"
color = "{COLOR_TOPIC}"
color_info = "{COLOR_INFO_TOPIC}"
depth = "{depth[0]}"
depth_info = "{depth[1]}"
world_frame = "base_link"

[robot]
joints = "/joint_states"

[instruction]
{instruction}

[trials]
kinds = ["naming", "manipulation"]
{extra}"""


def write_mapping(tmp: Path, text: str, name: str = "map.toml") -> Path:
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path
