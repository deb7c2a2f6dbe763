"""The importer's parts on hand-made inputs: mapping files, pairing, registration, tf, trial splits."""

from __future__ import annotations

import numpy as np
import pytest

from tests.ros2.conftest import mapping_text
from toolkit.errors import BagError, ConfigError
from toolkit.ros2.mapping import parse_mapping
from toolkit.ros2.pairing import PairingReport, nearest, pair_offsets_ns
from toolkit.ros2.registration import register_depth
from toolkit.ros2.split import TimedInstruction, split_trials
from toolkit.sim.cameras import Intrinsics

# ---- mapping files ------------------------------------------------------------------------------


def test_the_example_mappings_parse():
    from pathlib import Path

    for path in sorted(Path("pipelines").glob("ros2_*.toml")):
        mapping = parse_mapping(path.read_text(encoding="utf-8"), source=str(path))
        assert mapping.camera.color and mapping.camera.pair_tolerance_ms == 20.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('view = "front"', 'view = "Front Cam"'), r"\[camera\]: view must be lower-case"),
        (('world_frame = "base_link"', "pair_tolerance_ms = -1"), r"\[camera\]: pair_tolerance_ms must be"),
        (('kinds = ["naming", "manipulation"]', 'kinds = ["grasp"]'), r"\[trials\]: kinds must list"),
        (('topic = "/instruction"', 'topic = "/instruction"\nsidecar = "x.csv"'), r"exactly one of topic"),
        (("[robot]", "[robots]"), r"unknown table\(s\) \[robots\]"),
        (('joints = "/joint_states"', "joints = 3"), r"\[robot\] joints must be str"),
    ],
)
def test_a_bad_mapping_names_its_table_and_key(change, message):
    text = mapping_text().replace(*change)
    with pytest.raises(ConfigError, match=message):
        parse_mapping(text, source="m.toml")


# ---- pairing ------------------------------------------------------------------------------------


def test_nearest_and_offsets():
    depth = np.array([0, 66, 133, 200], dtype=np.int64)
    assert [nearest(depth, t) for t in (-5, 30, 34, 199, 400)] == [0, 0, 1, 3, 3]
    color = np.array([0, 33, 67, 100, 133], dtype=np.int64)
    assert pair_offsets_ns(color, depth).tolist() == [0, -33, -1, 33, 0]
    report = PairingReport.of(
        color * 1_000_000, depth * 1_000_000, tolerance_ns=20_000_000, observation_ns=[1_000_000]
    )
    assert report.frames == 5 and report.unpaired == 2 and report.max_ms == 33.0
    assert report.observation_ms == (1.0,)


# ---- registration ---------------------------------------------------------------------------------


def test_registration_with_the_same_camera_changes_nothing():
    k = Intrinsics(width=64, height=48, fx=60.0, fy=60.0, cx=32.0, cy=24.0)
    depth = np.random.default_rng(0).uniform(0.5, 1.0, (48, 64)).astype(np.float32)
    depth[5:9, 10:20] = 0.0
    assert np.array_equal(register_depth(depth, k, k, np.eye(4)), depth)


def test_registration_moves_a_plane_by_the_baseline():
    """A fronto-parallel plane at 1 m, seen by a depth camera 5 cm to the colour camera's left with half
    its resolution: in the colour image the plane is still at 1 m and fills it but for a border
    strip of 5 cm * f / 1 m pixels."""
    depth_k = Intrinsics(width=80, height=60, fx=50.0, fy=50.0, cx=40.0, cy=30.0)
    color_k = Intrinsics(width=160, height=120, fx=100.0, fy=100.0, cx=80.0, cy=60.0)
    color_from_depth = np.eye(4)
    color_from_depth[0, 3] = -0.05
    out = register_depth(np.ones((60, 80), np.float32), depth_k, color_k, color_from_depth)
    assert out.shape == (120, 160)
    assert np.allclose(out[out > 0], 1.0)
    filled_columns = np.nonzero((out > 0).all(axis=0))[0]
    assert filled_columns.min() == 0 and filled_columns.max() == 160 - 1 - 5


def test_the_nearer_surface_wins():
    """Two depth pixels that land on one colour pixel (a colour camera of half the resolution): the
    nearer reading is kept, as the nearer surface hides the farther."""
    depth_k = Intrinsics(width=2, height=1, fx=1.0, fy=1.0, cx=1.0, cy=0.5)
    color_k = Intrinsics(width=1, height=1, fx=0.5, fy=0.5, cx=0.5, cy=0.5)
    out = register_depth(np.array([[2.0, 1.25]], np.float32), depth_k, color_k, np.eye(4))
    assert out.tolist() == [[1.25]]


# ---- tf ----------------------------------------------------------------------------------------------


def test_tf_chains_static_and_dynamic_transforms():
    from types import SimpleNamespace as NS

    from toolkit.ros2.transforms import TransformBuffer

    def tf(parent, child, x, t_s=0):
        stamp = NS(sec=t_s, nanosec=0)
        transform = NS(translation=NS(x=x, y=0.0, z=0.0), rotation=NS(x=0.0, y=0.0, z=0.0, w=1.0))
        return NS(header=NS(frame_id=parent, stamp=stamp), child_frame_id=child, transform=transform)

    buffer = TransformBuffer()
    buffer.add(NS(transforms=[tf("base_link", "mount", 1.0)]), static=True)
    buffer.add(NS(transforms=[tf("mount", "/camera", 0.5, 1), tf("mount", "camera", 0.7, 2)]), static=False)
    assert buffer.lookup("base_link", "camera", 1_500_000_000)[0, 3] == pytest.approx(1.5)
    assert buffer.lookup("base_link", "camera", 3_000_000_000)[0, 3] == pytest.approx(1.7)
    assert buffer.lookup("camera", "base_link", 3_000_000_000)[0, 3] == pytest.approx(-1.7)
    assert buffer.lookup("base_link", "elsewhere", 0) is None


# ---- trial splits ----------------------------------------------------------------------------------


def _split(**trials: str):
    return parse_mapping(mapping_text(**trials), source="m.toml").trials


def test_kinds_take_turns_and_episodes_start_at_each_naming():
    said = [TimedInstruction(t * 10, f"i{t}") for t in range(5)]
    windows = split_trials(said, _split(), bag_start_ns=0, bag_end_ns=100, where="b")
    assert [w.kind for w in windows] == ["naming", "manipulation", "naming", "manipulation", "naming"]
    assert [w.episode for w in windows] == [0, 0, 1, 1, 2]
    assert [(w.start_ns, w.end_ns) for w in windows][-2:] == [(30, 40), (40, 101)]


def test_a_window_without_an_instruction_is_an_error():
    said = [TimedInstruction(500_000_000, "only one")]
    settings = _split(split='"windows"', windows="[[0.0, 1.0], [1.0, 2.0]]")
    with pytest.raises(BagError, match=r"window \[1, 2\] s holds no instruction"):
        split_trials(said, settings, bag_start_ns=0, bag_end_ns=3_000_000_000, where="b")
