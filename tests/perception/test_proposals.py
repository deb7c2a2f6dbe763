"""RGB-D proposals on rendered scenes: recall, no table proposals, plane estimation, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from tests.matcher.conftest import render
from toolkit.boxes import iou_xyxy
from toolkit.errors import PerceptionError
from toolkit.perception.proposals import ProposalConfig, fit_table_plane, propose, propose_boxes
from toolkit.perception.proposals import _pixel_rays as pixel_rays
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ViewFrame


def test_most_ground_truth_boxes_are_recovered(eval_scene: list[ViewFrame]) -> None:
    hits, total = 0, 0
    for frame in eval_scene:
        boxes = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics,
                              world_from_camera=frame.world_from_camera)
        assert boxes.dtype == np.float32 and boxes.shape[1] == 4
        for gt in frame.boxes:
            if gt.visible_fraction < 0.3:
                continue
            total += 1
            hits += max((iou_xyxy(b, gt.box_xyxy) for b in boxes), default=0.0) >= 0.5
    assert total >= 20
    assert hits / total >= 0.9


def test_no_proposal_lies_on_the_bare_table(eval_scene: list[ViewFrame]) -> None:
    for frame in eval_scene:
        for p in propose(frame.rgb, frame.depth_m, frame.intrinsics):
            on_object = frame.instance_mask[p.mask] > 0
            assert on_object.mean() > 0.8, f"{frame.view}: proposal {p.box_xyxy} is mostly table"
            assert p.mask.shape == frame.depth_m.shape and p.n_points == int(p.mask.sum())
            assert 0.0 < p.score <= 1.0


def test_one_object_gives_one_proposal_and_no_robot(catalog: Catalog) -> None:
    frames = render(catalog, 77, n_objects=1, include=["rubber_duck"])
    for frame in frames:
        proposals = propose(frame.rgb, frame.depth_m, frame.intrinsics)
        assert len(proposals) == 1, f"{frame.view}: {[p.box_xyxy for p in proposals]}"
        assert iou_xyxy(proposals[0].box_xyxy, frame.boxes[0].box_xyxy) >= 0.7
        robot = frame.instance_mask == 255
        assert not (proposals[0].mask & robot).any()


def test_an_object_meeting_the_arm_in_the_image_is_kept(catalog: Catalog) -> None:
    # The demo's scene (`nametk demo`): in the front view the spray bottle's top meets
    # the parked arm behind it; the mask's margin takes in a few arm pixels.
    frame = render(catalog, 0, n_objects=7, views=("front",))[0]
    bottle = next(b for b in frame.boxes if b.catalog_id == "spray_bottle")
    boxes = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics,
                          world_from_camera=frame.world_from_camera)
    assert max(iou_xyxy(b, bottle.box_xyxy) for b in boxes) >= 0.5


def test_the_table_plane_is_estimated_not_assumed(eval_scene: list[ViewFrame]) -> None:
    frame = eval_scene[0]
    rays = pixel_rays(frame.intrinsics, frame.depth_m.shape)
    plane = fit_table_plane(frame.depth_m, rays, world_from_camera=frame.world_from_camera)
    normal_world = frame.world_from_camera[:3, :3] @ plane.normal
    assert normal_world[2] > 0.999
    # The table top is z = 0: the camera's height above the fitted plane equals its world z.
    assert abs(plane.offset - frame.world_from_camera[2, 3]) < 0.005
    # Lying about the camera height changes nothing: the height comes from the data.
    lifted = frame.world_from_camera.copy()
    lifted[2, 3] += 0.3
    a = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera)
    b = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=lifted)
    np.testing.assert_array_equal(a, b)


def test_bad_inputs_raise_matcher_errors(eval_scene: list[ViewFrame]) -> None:
    frame = eval_scene[0]
    with pytest.raises(PerceptionError, match="differ in size"):
        propose(frame.rgb[:-1], frame.depth_m, frame.intrinsics)
    with pytest.raises(PerceptionError, match="cannot fit a table plane"):
        propose(frame.rgb, np.zeros_like(frame.depth_m), frame.intrinsics)
    with pytest.raises(PerceptionError, match="min_height_m"):
        ProposalConfig(min_height_m=0.0)
