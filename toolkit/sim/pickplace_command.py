"""`nametk sim pick-place`: one seeded pick-and-place episode, optionally filmed.

The command function is registered by the lead's cli.py; it raises the
toolkit's errors for bad input (the CLI turns them into exit code 1).
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Annotated

import typer

from toolkit.errors import RobotError, SceneError
from toolkit.sim.cameras import VIEW_NAMES

# Only for annotations: `nametk --help` must not load numpy's simulation stack, mujoco or cv2.
if TYPE_CHECKING:
    import numpy as np

    from toolkit.sim.catalog import Catalog
    from toolkit.sim.pickplace import PickPlaceOutcome
    from toolkit.sim.robot import JointState, StepHook
    from toolkit.sim.scene import SceneSpec
    from toolkit.sim.world import World


VIDEO_SIZE = (320, 240)
# MotionConfig.hook_every_steps (20) x timestep (2 ms): one frame per 40 ms of simulated time.
VIDEO_FPS = 25.0


def choose_pair(catalog: Catalog, rng: np.random.Generator) -> tuple[str, str]:
    """A random (src, dst) pair of catalog ids: a graspable source and a destination it can rest on
    (`toolkit.sim.support`: in a container, on a carrier or on a top its footprint fits), as the
    instruction generator chooses them outside its stress share."""
    from toolkit.sim.support import SupportTable

    supports = SupportTable.of(catalog)
    pairs = [(s.id, d.id) for s in catalog if s.graspable for d in catalog if supports.placement(s.id, d.id)]
    if not pairs:
        raise SceneError("the catalog has no graspable object that can rest on another")
    sources = sorted({s for s, _ in pairs})
    src = str(rng.choice(sources))
    return src, str(rng.choice([d for s, d in pairs if s == src]))


def scene_for(seed: int, catalog: Catalog, src_id: str | None,
              dst_id: str | None) -> tuple[SceneSpec, int, int]:
    """The 6-8-object scene of `seed` holding src and dst (chosen by `choose_pair` when not given),
    with their instance indices. Raises UnknownObjectError / RobotError / SceneError on bad input."""
    if (src_id is None) != (dst_id is None):
        raise SceneError("give both --src and --dst, or neither")
    import numpy as np

    from toolkit.sim.scene import EVAL_OBJECT_RANGE, sample_scene

    if src_id is None or dst_id is None:
        src_id, dst_id = choose_pair(catalog, np.random.default_rng([seed, 1]))
    src_obj, _ = catalog[src_id], catalog[dst_id]  # unknown ids raise UnknownObjectError
    if not src_obj.graspable:
        raise RobotError(f"object {src_id!r} is not graspable: the Panda cannot pick it top-down")
    if src_id == dst_id:
        raise SceneError(f"source and destination are the same object {src_id!r}")
    spec = sample_scene(seed, catalog, object_range=EVAL_OBJECT_RANGE, include=(src_id, dst_id))
    return spec, spec.catalog_ids.index(src_id), spec.catalog_ids.index(dst_id)


class EpisodeVideo:
    """Writes an mp4 of one view while a robot moves: call `hook` from the robot's StepHook."""

    def __init__(self, path: Path, world: World, view: str, *, size: tuple[int, int] = VIDEO_SIZE,
                 fps: float = VIDEO_FPS) -> None:
        import cv2
        import mujoco

        from toolkit.sim.gl import select_gl_backend

        select_gl_backend(strict=True)
        self.path, self.view, self.world = path, view, world
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)
        if not self._writer.isOpened():
            raise SceneError(f"cannot open {path} for writing an mp4 video")
        self._renderer = mujoco.Renderer(world.model, size[1], size[0])
        self._shadow_flag = mujoco.mjtRndFlag.mjRND_SHADOW
        self._cv2 = cv2
        self.frames = 0
        self._closed = False

    def hook(self, state: JointState) -> None:
        del state  # the frame shows the whole world, not just the joints
        r = self._renderer
        r.update_scene(self.world.data, camera=self.view)
        # Shadows triple the cost of a small software-rendered frame; a preview does without.
        r.scene.flags[self._shadow_flag] = 0
        rgb = r.render()
        self._writer.write(self._cv2.cvtColor(rgb, self._cv2.COLOR_RGB2BGR))
        self.frames += 1

    def __enter__(self) -> EpisodeVideo:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.release()
        self._renderer.close()


def pick_place(
    seed: Annotated[int, typer.Option(help="Scene seed (6-8 objects).")] = 0,
    src: Annotated[str | None, typer.Option(help="Catalog id of the object to pick (with --dst).")] = None,
    dst: Annotated[str | None, typer.Option(help="Catalog id of the destination (with --src).")] = None,
    video: Annotated[Path | None, typer.Option(help="Write an mp4 of the episode here.")] = None,
    view: Annotated[str | None, typer.Option(
        help=f"Force the camera view the boxes come from ({', '.join(VIEW_NAMES)}); default: the view "
             "where the worse-seen of src and dst is seen best.")] = None,
) -> None:
    """Run one scripted pick-and-place in a seeded scene, given ground-truth boxes of src and dst.

    Exits 0 when the episode ran (whatever its outcome, which is printed) and
    1 on bad input (unknown id, src not graspable, object not visible).

    Example: nametk sim pick-place --seed 3 --src cola_can --dst wooden_tray --video out/pp.mp4
    """
    if view is not None and view not in VIEW_NAMES:
        raise SceneError(f"unknown view {view!r}; choose one of {', '.join(VIEW_NAMES)}")
    import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.pickplace import run_scene_episode

    catalog = default_catalog()
    spec, src_index, dst_index = scene_for(seed, catalog, src, dst)
    videos: list[EpisodeVideo] = []

    def make_hook(world: World, used_view: str) -> StepHook:
        assert video is not None
        videos.append(EpisodeVideo(video, world, used_view))
        return videos[-1].hook

    try:
        _, outcome = run_scene_episode(spec, catalog, src_index=src_index, dst_index=dst_index, view=view,
                                       hook_factory=make_hook if video is not None else None)
    finally:
        for v in videos:
            v.close()
    _print_outcome(spec, outcome, outcome.view, video if videos else None)


def _print_outcome(spec: SceneSpec, outcome: PickPlaceOutcome, view: str, video: Path | None) -> None:
    ids = spec.catalog_ids
    verdict = "success" if outcome.success else "failure"
    color = typer.colors.GREEN if outcome.success else typer.colors.YELLOW
    typer.echo(f"scene seed {spec.seed}: {', '.join(ids)}")
    typer.echo(f"view: {view}")
    typer.echo(f"pick {ids[outcome.src_index]} (#{outcome.src_index}) -> place on/in "
               f"{ids[outcome.dst_index]} (#{outcome.dst_index})")
    typer.secho(f"{verdict}: {outcome.reason}" + (f" ({outcome.error})" if outcome.error else ""), fg=color)
    typer.echo(f"duration: {outcome.sim_s:.1f} s simulated, {outcome.wall_s:.2f} s wall, "
               f"{outcome.cpu_s:.2f} s CPU")
    if video is not None:
        typer.echo(f"video: {video}")
