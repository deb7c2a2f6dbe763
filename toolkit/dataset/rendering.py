"""Sampling, rendering and storing one scene (runs inside a worker process).

Seeds: scene i of a dataset with seed S samples its scene with
`scene_seed(S, i)` and draws its language with `language_rng(S, i)`, so
every scene is reproducible on its own, whatever the worker count or the
order in which scenes finish.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit.dataset.scene_files import write_scene
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.scene import SceneSpec, rebuild

_SCENE_STREAM, _LANGUAGE_STREAM = 0, 1


def scene_seed(seed: int, index: int) -> int:
    """The sampling seed of scene `index` of a dataset made with `seed` (a 32-bit int)."""
    return int(np.random.SeedSequence([seed, index, _SCENE_STREAM]).generate_state(1, np.uint32)[0])


def language_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of scene `index`'s instructions, view choices and names."""
    return np.random.default_rng(np.random.SeedSequence([seed, index, _LANGUAGE_STREAM]))


@dataclass(frozen=True)
class RenderSettings:
    """Image size in pixels, the views to render, and whether to run the visible-fraction pass."""

    views: tuple[str, ...]
    width: int
    height: int
    amodal: bool = True


@dataclass(frozen=True)
class RenderedScene:
    spec: SceneSpec
    frames: tuple[ViewFrame, ...]
    timings_s: dict[str, float]


def render_and_store(
    spec: SceneSpec, catalog: Catalog, settings: RenderSettings, *, root: Path, scene_rel: str
) -> RenderedScene:
    """Render the spec's views and write its files under `root / scene_rel`."""
    t0 = time.perf_counter()
    world = rebuild(spec, catalog)
    with SceneRenderer(
        world, width=settings.width, height=settings.height, amodal=settings.amodal
    ) as renderer:
        frames = tuple(renderer.render_views(settings.views))
    t1 = time.perf_counter()
    write_scene(root, scene_rel, spec, frames)
    t2 = time.perf_counter()
    return RenderedScene(spec=spec, frames=frames, timings_s={"render": t1 - t0, "encode": t2 - t1})
