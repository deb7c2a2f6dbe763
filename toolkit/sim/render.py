"""Headless rendering of a world's four views: RGB, metric depth, instance masks, boxes.

The GL backend is EGL, falling back to OSMesa (see gl.py). Depth is metres
along the camera axis with 0 where nothing was hit. Boxes are pixel `xyxy`
of the visible part of each object, with the fraction of the object that is
visible (visible pixels over the pixels it covers when rendered alone,
measured at a quarter of the resolution).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np

from toolkit.errors import RenderError
from toolkit.perception.observation import Observation
from toolkit.sim.cameras import VIEW_NAMES, Intrinsics, world_from_camera
from toolkit.sim.gl import select_gl_backend
from toolkit.sim.world import World

# Depth beyond this is the background (MuJoCo returns zfar * extent there).
MAX_DEPTH_M = 10.0
AMODAL_SCALE = 0.25
_HIDDEN_GROUP = 5


@dataclass(frozen=True)
class ObjectBox:
    """The visible extent of one object in one view."""

    index: int
    catalog_id: str
    box_xyxy: tuple[float, float, float, float]
    visible_px: int
    visible_fraction: float

    def to_dict(self) -> dict[str, object]:
        return {
            "index": self.index,
            "catalog_id": self.catalog_id,
            "box_xyxy": list(self.box_xyxy),
            "visible_px": self.visible_px,
            "visible_fraction": self.visible_fraction,
        }


@dataclass(frozen=True)
class ViewTruth:
    """What only the simulator knows about one view: instance_mask (H, W) uint8 (object k is
    k + 1, robot 255, else 0) and the objects' visible boxes. Only the judge reads it."""

    view: str
    instance_mask: np.ndarray
    boxes: tuple[ObjectBox, ...]

    def box_of(self, index: int) -> ObjectBox | None:
        return next((b for b in self.boxes if b.index == index), None)


@dataclass(frozen=True)
class ViewFrame:
    """One rendered view: the camera's `observation` and the simulator's `truth`, kept apart.

    Datasets and benchmarks hold both; trials, skills and models take only the
    observation, so they cannot reach the truth by accident. The read-only
    shortcuts below serve the dataset code.
    """

    observation: Observation
    truth: ViewTruth

    @property
    def view(self) -> str:
        return self.observation.view

    @property
    def rgb(self) -> np.ndarray:
        return self.observation.rgb

    @property
    def depth_m(self) -> np.ndarray:
        return self.observation.depth_m

    @property
    def intrinsics(self) -> Intrinsics:
        return self.observation.intrinsics

    @property
    def world_from_camera(self) -> np.ndarray:
        return self.observation.world_from_camera

    @property
    def instance_mask(self) -> np.ndarray:
        return self.truth.instance_mask

    @property
    def boxes(self) -> tuple[ObjectBox, ...]:
        return self.truth.boxes

    def box_of(self, index: int) -> ObjectBox | None:
        return self.truth.box_of(index)


def make_frame(view: str, rgb: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics,
               world_from_camera: np.ndarray, instance_mask: np.ndarray,
               boxes: tuple[ObjectBox, ...], *, time_ns: int = 0) -> ViewFrame:
    """A ViewFrame from its parts (the observation's, then the truth's)."""
    return ViewFrame(Observation(view, rgb, depth_m, intrinsics, world_from_camera, time_ns),
                     ViewTruth(view, instance_mask, boxes))


def boxes_from_mask(mask: np.ndarray, labels: Sequence[int]) -> dict[int, tuple[tuple[float, ...], int]]:
    """Pixel-edge xyxy and pixel count of each label present in a mask."""
    out: dict[int, tuple[tuple[float, ...], int]] = {}
    for label in labels:
        ys, xs = np.nonzero(mask == label)
        if xs.size:
            out[label] = (
                (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)),
                int(xs.size),
            )
    return out


class SceneRenderer:
    """Renders views of one world; a context manager that owns its GL contexts."""

    def __init__(self, world: World, *, width: int = 640, height: int = 480, amodal: bool = True) -> None:
        select_gl_backend(strict=True)
        import mujoco

        self._mujoco = mujoco
        self.world, self.width, self.height = world, width, height
        self.amodal = amodal
        try:
            self._renderer = mujoco.Renderer(world.model, height, width)
        except Exception as exc:  # mujoco raises plain RuntimeError/ValueError here
            raise RenderError(
                f"cannot create a {width}x{height} renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}"
            ) from exc
        self._labels = world.body_label_table()[world.model.geom_bodyid]
        self._closed = False

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._renderer.close()

    def render_views(self, views: Sequence[str] = VIEW_NAMES) -> list[ViewFrame]:
        return [self.render_view(v) for v in views]

    def render_rgb(self, view: str, *, shadows: bool = True) -> np.ndarray:
        """Only the RGB image (the benchmarked hot path of data generation); `shadows=False` renders
        about 3x faster at 320x240 (films for people, not training images)."""
        r = self._renderer
        r.update_scene(self.world.data, camera=view)
        if not shadows:
            r.scene.flags[self._mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        return r.render().copy()

    def render_view(self, view: str) -> ViewFrame:
        if view not in {c.name for c in self.world.cameras}:
            raise RenderError(
                f"unknown view {view!r}; this world has {', '.join(c.name for c in self.world.cameras)}"
            )
        r = self._renderer
        r.update_scene(self.world.data, camera=view)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[depth > MAX_DEPTH_M] = 0.0
        mask = self._segment(r, view)
        return make_frame(view, rgb, depth, self.intrinsics(view), self.world_from_camera(view), mask,
                          self._boxes(mask, view))

    def intrinsics(self, view: str) -> Intrinsics:
        fovy = float(self.world.model.cam(view).fovy[0])
        return Intrinsics.from_fovy(self.width, self.height, fovy)

    def world_from_camera(self, view: str) -> np.ndarray:
        data = self.world.data
        cam = self.world.model.cam(view).id
        return world_from_camera(data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy())

    def _segment(self, renderer: object, view: str) -> np.ndarray:
        r = renderer
        r.enable_segmentation_rendering()  # type: ignore[attr-defined]
        r.update_scene(self.world.data, camera=view)  # type: ignore[attr-defined]
        seg = r.render()  # type: ignore[attr-defined]
        r.disable_segmentation_rendering()  # type: ignore[attr-defined]
        geom_ids, obj_types = seg[..., 0], seg[..., 1]
        is_geom = (obj_types == int(self._mujoco.mjtObj.mjOBJ_GEOM)) & (geom_ids >= 0)
        mask = np.zeros(geom_ids.shape, dtype=np.uint8)
        mask[is_geom] = self._labels[geom_ids[is_geom]]
        return mask

    def _boxes(self, mask: np.ndarray, view: str) -> tuple[ObjectBox, ...]:
        found = boxes_from_mask(mask, [i.label for i in self.world.instances])
        alone = self._amodal_pixels(view, [i.index for i in self.world.instances if i.label in found])
        boxes = []
        for inst in self.world.instances:
            if inst.label not in found:
                continue
            box, px = found[inst.label]
            fraction = 1.0
            if inst.index in alone and alone[inst.index] > 0:
                fraction = min(1.0, px * AMODAL_SCALE**2 / alone[inst.index])
            boxes.append(
                ObjectBox(
                    index=inst.index,
                    catalog_id=inst.catalog_id,
                    box_xyxy=(box[0], box[1], box[2], box[3]),
                    visible_px=px,
                    visible_fraction=round(fraction, 4),
                )
            )
        return tuple(boxes)

    def _amodal_pixels(self, view: str, indices: Sequence[int]) -> dict[int, int]:
        """Pixels each object covers when the others are hidden (at AMODAL_SCALE)."""
        if not self.amodal or not indices:
            return {}
        model = self.world.model
        saved = model.geom_group.copy()
        option = self._mujoco.MjvOption()
        option.geomgroup[_HIDDEN_GROUP] = 0
        geom_label = self._labels
        out: dict[int, int] = {}
        r = self._renderer
        r.enable_segmentation_rendering()
        try:
            with _small_viewport(r, AMODAL_SCALE):
                for index in indices:
                    label = index + 1
                    model.geom_group[:] = np.where(geom_label == label, saved, _HIDDEN_GROUP)
                    r.update_scene(self.world.data, camera=view, scene_option=option)
                    ids = r.render()[..., 0]
                    out[index] = int(np.count_nonzero(geom_label[ids[ids >= 0]] == label))
        finally:
            model.geom_group[:] = saved
            r.disable_segmentation_rendering()
        return out


@contextmanager
def _small_viewport(renderer: Any, scale: float) -> Iterator[None]:
    """Render into the lower-left corner of the renderer's own buffer at `scale`.

    A second, small mujoco.Renderer would cost a GL context and a texture
    upload per world (~0.25 s, more than the renders themselves), so the
    amodal pass shrinks the viewport of the one renderer instead. This touches
    mujoco.Renderer's private `_rect`/`_width`/`_height` (MuJoCo is pinned).
    """
    import mujoco

    saved = renderer._rect, renderer._width, renderer._height
    width, height = max(1, round(saved[1] * scale)), max(1, round(saved[2] * scale))
    renderer._rect = mujoco.MjrRect(0, 0, width, height)
    renderer._width, renderer._height = width, height
    try:
        yield
    finally:
        renderer._rect, renderer._width, renderer._height = saved
