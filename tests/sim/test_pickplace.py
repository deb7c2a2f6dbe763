"""Whole pick-and-place episodes, the success check, and the `pick-place` command."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from toolkit.errors import NametkError
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.sim.catalog import default_catalog
from toolkit.sim.pickplace import Box, EpisodeConfig, Perceived, best_view, run_pick_place, run_scene_episode
from toolkit.sim.pickplace_command import pick_place, scene_for
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.robot import SimRobot
from toolkit.sim.scene import rebuild
from toolkit.sim.skills import pick, target_points
from toolkit.sim.success import SuccessConfig, check_success, settle_object


def _episode(seed: int) -> tuple[Any, Any]:
    catalog = default_catalog()
    spec, src, dst = scene_for(seed, catalog, None, None)
    _, outcome = run_scene_episode(spec, catalog, src_index=src, dst_index=dst)
    return spec, outcome


def _seed5_front() -> tuple[Any, Any, int, int, Any, Any]:
    """(catalog, spec, src, dst, world, front frame) of the seed-5 episode's scene."""
    catalog = default_catalog()
    spec, src, dst = scene_for(5, catalog, None, None)
    world = rebuild(spec, catalog)
    with SceneRenderer(world, amodal=False) as renderer:
        frame = renderer.render_view("front")
    return catalog, spec, src, dst, world, frame


def test_seeded_pick_and_place_succeeds() -> None:
    _, outcome = _episode(5)
    assert outcome.error == ""
    assert outcome.held_index == outcome.src_index
    assert outcome.success, outcome.reason
    assert outcome.stage == "done"
    assert 0 < outcome.sim_s < 40


@pytest.mark.slow
@pytest.mark.parametrize("seed", [6, 8])
def test_more_seeded_pick_and_places_succeed(seed: int) -> None:
    _, outcome = _episode(seed)
    assert outcome.success, (outcome.reason, outcome.error)


def test_wrong_box_picks_the_wrong_object() -> None:
    catalog, _spec, src, dst, world, frame = _seed5_front()
    decoy = next(b for b in frame.boxes if b.index not in (src, dst)
                 and catalog[b.catalog_id].graspable and b.visible_fraction > 0.9)
    dst_box = frame.box_of(dst)
    assert dst_box is not None
    start = world.data.xpos[world.instances[src].body_id].copy()
    outcome = run_pick_place(world, _truth_seen(frame, decoy.box_xyxy, dst_box.box_xyxy), src_index=src,
                             dst_index=dst)
    assert outcome.picked_label == decoy.index + 1
    assert outcome.held_index == decoy.index
    assert not outcome.success
    assert "table" in outcome.reason
    assert np.linalg.norm(world.data.xpos[world.instances[src].body_id] - start) < 0.01


def _truth_seen(frame: ViewFrame, src_box: Box, dst_box: Box) -> Perceived:
    """Boxes in `frame` with the sim's instance mask as the label image (these tests test the skills)."""
    return Perceived(frame.observation, frame.instance_mask, src_box, dst_box)


def _empty_table_box(frame: Any, size: int = 24) -> tuple[float, float, float, float]:
    """A box over table only (label 0) near the image centre, where a pick finds no object."""
    free = frame.instance_mask == 0
    h, w = free.shape
    for y in range(h // 2, h - size, 8):
        for x in range(w // 4, w - size, 8):
            if free[y : y + size, x : x + size].all():
                return (float(x), float(y), float(x + size), float(y + size))
    raise AssertionError("no empty table patch in view")


def test_a_failed_pick_is_retried_after_looking_again() -> None:
    catalog, spec, src, dst, world, frame = _seed5_front()
    src_box, dst_box = frame.box_of(src), frame.box_of(dst)
    assert src_box is not None and dst_box is not None
    looks: list[int] = []

    def look_again() -> Perceived:
        looks.append(1)
        with SceneRenderer(world, amodal=False) as renderer:
            again = renderer.render_view("front")
        seen_src, seen_dst = again.box_of(src), again.box_of(dst)
        assert seen_src is not None and seen_dst is not None
        return _truth_seen(again, seen_src.box_xyxy, seen_dst.box_xyxy)

    # The first perception is wrong (an empty patch of table): the pick fails, the robot looks again.
    wrong = _empty_table_box(frame)
    once = run_pick_place(rebuild(spec, catalog), _truth_seen(frame, wrong, dst_box.box_xyxy), src_index=src,
                          dst_index=dst, config=EpisodeConfig(pick_attempts=1), reperceive=look_again)
    assert not once.success and once.reason == "robot error during pick" and once.pick_attempts == 1
    assert looks == []
    outcome = run_pick_place(world, _truth_seen(frame, wrong, dst_box.box_xyxy), src_index=src,
                             dst_index=dst, reperceive=look_again)
    assert looks == [1]
    assert outcome.pick_attempts == 2
    assert outcome.success, (outcome.reason, outcome.error)


def test_lifting_and_putting_back_is_not_success() -> None:
    _catalog, _spec, src, dst, world, frame = _seed5_front()
    box = frame.box_of(src)
    assert box is not None
    robot = SimRobot(world)
    robot.unpark()
    grasp = pick(robot, box.box_xyxy, frame.observation, frame.instance_mask)
    lifted_z = world.data.xpos[world.instances[src].body_id][2]
    assert lifted_z > 0.05  # it really was lifted
    x, y, z = grasp.position_m
    robot.move_to((x, y, z + 0.01), robot.hand_yaw(), linear=True)
    robot.open_gripper()
    robot.move_to((x, y, 0.35), robot.hand_yaw(), linear=True)
    robot.park()
    settle_object(world, src, SuccessConfig())
    verdict = check_success(world, src, dst)
    assert not verdict.success
    assert verdict.touches_table and not verdict.touches_robot
    assert verdict.reason.startswith("the object rests on the table")


def _reports_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """As the lead's cli.py does: toolkit errors become a message and exit code 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except NametkError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=1) from exc

    return wrapper


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command("pick-place")(_reports_errors(pick_place))

    @app.command("noop")
    def _noop() -> None:  # a second command keeps typer from collapsing the app into one command
        pass

    return app


def test_cli_rejects_an_unknown_object_id() -> None:
    result = CliRunner().invoke(_app(), ["pick-place", "--seed", "1", "--src", "no_such_thing",
                                         "--dst", "wooden_tray"])
    assert result.exit_code == 1
    assert "no_such_thing" in result.output


def test_cli_rejects_a_source_that_cannot_be_grasped() -> None:
    result = CliRunner().invoke(_app(), ["pick-place", "--seed", "1", "--src", "wooden_tray",
                                         "--dst", "white_bowl"])
    assert result.exit_code == 1
    assert "'wooden_tray' is not graspable" in result.output


def test_box_label_is_the_boxed_object_not_a_nearer_occluder() -> None:
    # Seed 5017, front view: the water bottle in front covers most of the ketchup bottle's box, but
    # spills out of it; the ketchup bottle fills the box edge to edge.
    catalog = default_catalog()
    spec, src, _ = scene_for(5017, catalog, None, None)
    world = rebuild(spec, catalog)
    with SceneRenderer(world, amodal=False) as renderer:
        frame = renderer.render_view("front")
    box = frame.box_of(src)
    assert box is not None
    assert target_points(box.box_xyxy, frame.observation, frame.instance_mask).label == src + 1


def test_best_view_shows_both_objects_better_than_a_poor_forced_view() -> None:
    # Seed 5049: the marker pen is nearly hidden in the front view (12 px).
    catalog = default_catalog()
    spec, src, dst = scene_for(5049, catalog, None, None)
    world = rebuild(spec, catalog)
    with SceneRenderer(world, amodal=True) as renderer:
        frames = renderer.render_views(VIEW_NAMES)
    chosen = best_view(frames, src, dst)
    front = next(f for f in frames if f.view == "front")
    pen_front, pen_best = front.box_of(src), chosen.box_of(src)
    assert chosen.view != "front"
    assert pen_best is not None and pen_best.visible_px >= 20
    assert pen_front is None or pen_front.visible_px < pen_best.visible_px
