"""Schema v1 helpers: depth quantisation, stamps, quaternions, topic names, JSON schemas."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolkit.recording import schema


def test_quantised_depth_survives_the_round_trip_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.0, 65.0, (97, 131)).astype(np.float32)
    q = schema.quantise_depth_m(depth)
    assert q.dtype == np.float32
    assert np.array_equal(schema.depth_from_mm(schema.depth_to_mm(q)), q)
    assert np.array_equal(schema.quantise_depth_m(q), q)
    assert np.abs(q - depth).max() <= 0.0005 + 1e-5  # half a mm, plus float32 rounding at 65 m


def test_every_millimetre_value_round_trips() -> None:
    mm = np.arange(0, 65536, dtype=np.uint16)
    assert np.array_equal(schema.depth_to_mm(schema.depth_from_mm(mm)), mm)


def test_depth_without_a_reading_becomes_zero() -> None:
    depth = np.array([np.nan, -0.5, np.inf, 70.0, 0.0, 0.0004, 0.0006], dtype=np.float32)
    assert schema.depth_to_mm(depth).tolist() == [0, 0, 0, 0, 0, 0, 1]


def test_stamps_split_nanoseconds() -> None:
    t = 1_760_000_000_987_654_321
    assert schema.stamp(t) == {"sec": 1_760_000_000, "nsec": 987_654_321}
    assert schema.time_ns_from_stamp(schema.stamp(t)) == t


@pytest.mark.parametrize("seed", range(6))
def test_quaternions_round_trip_rotations(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation = q * np.sign(np.linalg.det(q))
    quat = schema.quat_xyzw_from_rotation(rotation)
    assert quat[3] >= 0 and np.linalg.norm(quat) == pytest.approx(1.0)
    np.testing.assert_allclose(schema.rotation_from_quat_xyzw(quat), rotation, atol=1e-12)


@pytest.mark.parametrize(
    "rotation",
    [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])],
)
def test_quaternions_of_half_turns(rotation: np.ndarray) -> None:
    np.testing.assert_allclose(
        schema.rotation_from_quat_xyzw(schema.quat_xyzw_from_rotation(rotation)), rotation
    )


def test_topic_names_parse_back() -> None:
    assert schema.camera_topic_parts(schema.rgb_topic("left")) == ("left", "rgb")
    assert schema.camera_topic_parts(schema.pose_topic("back")) == ("back", "pose")
    assert schema.camera_topic_parts("/camera/front/thermal") is None
    assert schema.execution_view(schema.execution_topic("right")) == "right"
    assert schema.execution_view("/camera/right/rgb") is None


def test_json_schemas_are_json_and_name_their_required_keys() -> None:
    for topic, topic_schema in schema.JSON_SCHEMAS.items():
        assert json.loads(schema.schema_bytes(topic_schema))["type"] == "object"
        assert set(topic_schema["required"]) <= set(topic_schema["properties"]), topic
    assert schema.required_keys(schema.JOINT_STATES_TOPIC) == ("stamp", "names", "positions", "velocities")
    assert schema.required_keys(schema.OUTCOME_TOPIC) == ("success", "reason")
    assert schema.required_keys(schema.pose_topic("front"))[-1] == "world_from_camera"
    assert schema.required_keys("/trial/extra") == ()
