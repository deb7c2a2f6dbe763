"""Rendered scenes shared by the matcher tests (real MuJoCo, seeded)."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

import toolkit.sim  # noqa: F401  (selects the GL backend before mujoco loads)
from toolkit.sim.catalog import Catalog, default_catalog
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.scene import rebuild, sample_scene


@pytest.fixture(scope="session")
def catalog() -> Catalog:
    return default_catalog()


def render(catalog: Catalog, seed: int, *, n_objects: int | None = None,
           object_range: tuple[int, int] = (6, 8), include: Sequence[str] = (),
           views: Sequence[str] = ("front", "back", "left", "right"),
           amodal: bool = False) -> list[ViewFrame]:
    spec = sample_scene(seed, catalog, n_objects=n_objects, object_range=object_range, include=include)
    with SceneRenderer(rebuild(spec, catalog), amodal=amodal) as renderer:
        return renderer.render_views(views)


@pytest.fixture(scope="session")
def eval_scene(catalog: Catalog) -> list[ViewFrame]:
    """A 6-8-object scene in four views, with visible fractions."""
    return render(catalog, 4242, amodal=True)
