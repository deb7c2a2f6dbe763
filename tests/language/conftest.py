"""Shared fixtures: the catalog, cameras and hand-built scenes (no rendering)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from toolkit.language.context import SceneContext, hand_built_context
from toolkit.sim.cameras import default_camera_poses, world_from_camera
from toolkit.sim.catalog import Catalog, default_catalog

Placement = tuple[str, tuple[float, float, float]]
SceneMaker = Callable[..., SceneContext]


def _camera(view: str) -> np.ndarray:
    pose = next(p for p in default_camera_poses() if p.name == view)
    return world_from_camera(np.asarray(pose.pos_m), pose.world_from_mjcam_rotation())


@pytest.fixture(scope="session")
def catalog() -> Catalog:
    return default_catalog()


@pytest.fixture(scope="session")
def make_scene() -> SceneMaker:
    """make_scene(("cola_can", (x, y, z)), ..., view="front") -> SceneContext, every object visible."""

    def make(*placements: Placement, view: str = "front") -> SceneContext:
        return hand_built_context(list(placements), world_from_camera=_camera(view), view=view)

    return make


@pytest.fixture
def mixed_scene(make_scene: SceneMaker) -> SceneContext:
    # The front camera sits at +x looking towards -x: its right is world +y, nearer is larger x.
    return make_scene(
        ("water_bottle", (0.0, 0.10, 0.0)),
        ("ketchup_bottle", (0.0, -0.10, 0.0)),
        ("cat_figure", (0.12, 0.0, 0.0)),
        ("white_bowl", (-0.12, 0.0, 0.0)),
        ("cola_can", (0.05, 0.20, 0.0)),
        ("red_cup", (-0.05, -0.2, 0.0)),
    )
