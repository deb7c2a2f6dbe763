"""open_trial / TrialLog / stream_messages: everything written comes back as it was written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.recording.conftest import T0_NS, VIEWS, Written, metadata, raw_mcap
from toolkit.errors import RecordingError
from toolkit.recording import open_trial, schema, stream_messages
from toolkit.recording.reader import Transform


def test_observations_come_back_bit_for_bit(trial: Written) -> None:
    log = open_trial(trial.path)
    got = log.observations()
    assert list(got) == list(VIEWS)
    for obs in trial.observations:
        back = got[obs.view]
        assert back.rgb.dtype == np.uint8 and np.array_equal(back.rgb, obs.rgb)
        assert back.depth_m.dtype == np.float32 and np.array_equal(back.depth_m, obs.depth_m)
        assert back.intrinsics == obs.intrinsics
        assert back.world_from_camera.dtype == np.float64
        assert np.array_equal(back.world_from_camera, obs.world_from_camera)
        assert back.time_ns == obs.time_ns
    assert [o.view for o in log.observation_history()] == list(VIEWS)


def test_json_topics_come_back_equal(trial: Written) -> None:
    log = open_trial(trial.path)
    for topic, written in trial.json.items():
        assert log.json_messages(topic) == [payload for _, payload in written], topic
        assert [m.log_time_ns for m in log.messages([topic])] == [t for t, _ in written]


def test_joint_states_are_fully_specified(trial: Written) -> None:
    got = open_trial(trial.path).json_messages(schema.JOINT_STATES_TOPIC)
    assert len(got) == len(trial.joint_states)
    for payload, js in zip(got, trial.joint_states, strict=True):
        assert payload == {
            "stamp": {"sec": js.time_ns // 10**9, "nsec": js.time_ns % 10**9},
            "names": list(js.names),
            "positions": list(js.positions),
            "velocities": list(js.velocities),
        }
        assert schema.time_ns_from_stamp(payload["stamp"]) == js.time_ns


def test_tf_holds_cameras_then_the_end_effector(trial: Written) -> None:
    tfs = list(open_trial(trial.path).messages([schema.TF_TOPIC]))
    cameras = [tf for m in tfs[: len(VIEWS)] for tf in m.data]
    assert [tf.child_frame_id for tf in cameras] == [f"camera_{v}" for v in VIEWS]
    for tf, obs in zip(cameras, trial.observations, strict=True):
        assert isinstance(tf, Transform) and tf.parent_frame_id == "world"
        assert np.array_equal(tf.translation_m, obs.world_from_camera[:3, 3])
        rotation = schema.rotation_from_quat_xyzw(tf.quat_xyzw)
        np.testing.assert_allclose(rotation, obs.world_from_camera[:3, :3], atol=1e-12)
    hand = [(m.log_time_ns, m.data[0]) for m in tfs[len(VIEWS) :]]
    assert len(hand) == len(trial.end_effector)
    for (t, tf), (t_written, position, quat) in zip(hand, trial.end_effector, strict=True):
        assert (t, tf.time_ns, tf.child_frame_id) == (t_written, t_written, "end_effector")
        assert np.array_equal(tf.translation_m, position) and np.array_equal(tf.quat_xyzw, quat)


def test_execution_frames_are_close_jpeg(trial: Written) -> None:
    got = list(open_trial(trial.path).messages([schema.execution_topic("front")]))
    assert [m.log_time_ns for m in got] == [t for _, t, _ in trial.frames]
    for msg, (_, _, frame) in zip(got, trial.frames, strict=True):
        assert msg.data.shape == frame.shape and msg.data.dtype == np.uint8
        assert np.abs(msg.data.astype(int) - frame).mean() < 3.0


def test_calibration_is_intrinsics_and_rgb_depth_decode(trial: Written) -> None:
    log = open_trial(trial.path)
    obs = trial.observations[0]
    (calib,) = [m.data for m in log.messages([schema.calibration_topic(obs.view)])]
    assert calib == obs.intrinsics
    (depth,) = [m.data for m in log.messages([schema.depth_topic(obs.view)])]
    assert np.array_equal(depth, obs.depth_m)


def test_metadata_and_attachments_round_trip(trial: Written) -> None:
    log = open_trial(trial.path)
    assert log.metadata == {**metadata(), "schema_version": "1", "toolkit_version": "0.1.0"}
    assert log.attachments == trial.attachments
    assert log.schema_version == schema.SCHEMA_VERSION
    assert log.start_time_ns == T0_NS


def test_messages_are_in_log_time_order_and_counted(trial: Written) -> None:
    log = open_trial(trial.path)
    times = [m.log_time_ns for m in log.messages(decode=False)]
    assert times == sorted(times)
    counts = log.topic_counts()
    assert sum(counts.values()) == len(times)
    assert counts[schema.JOINT_STATES_TOPIC] == len(trial.joint_states)
    assert counts[schema.TF_TOPIC] == len(VIEWS) + len(trial.end_effector)
    by_topic = {t.topic: t for t in log.topics()}
    js = by_topic[schema.JOINT_STATES_TOPIC]
    assert (js.first_ns, js.last_ns) == (trial.joint_states[0].time_ns, trial.joint_states[-1].time_ns)
    assert js.rate_hz == pytest.approx(100.0)


def test_stream_messages_match_the_indexed_read(trial: Written) -> None:
    log = open_trial(trial.path)
    indexed = sorted((m.topic, m.log_time_ns) for m in log.messages(decode=False))
    streamed = list(stream_messages(trial.path))
    assert sorted((m.topic, m.log_time_ns) for m in streamed) == indexed
    first_rgb = next(m for m in streamed if m.topic == schema.rgb_topic("front"))
    assert np.array_equal(first_rgb.data, trial.observations[0].rgb)


def test_small_topics_do_not_share_chunks_with_images(trial: Written) -> None:
    from mcap.reader import make_reader

    with open(trial.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    image = {c.id for c in summary.channels.values() if summary.schemas[c.schema_id].name.endswith("Image")}
    for chunk in summary.chunk_indexes:
        ids = set(chunk.message_index_offsets)
        assert ids <= image or not ids & image, "a chunk mixes image and small topics"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        (b"not an mcap file at all", "not an MCAP file"),
        (b"\x89MCAP0\r\n" + b"\x01" * 64, "truncated MCAP"),
    ],
)
def test_unreadable_files_are_refused_by_name(tmp_path: Path, content: bytes | None, message: str) -> None:
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RecordingError, match=message) as info:
        open_trial(path)
    assert str(path) in str(info.value)


def test_a_newer_schema_version_is_refused(tmp_path: Path) -> None:
    md = {**metadata(), "schema_version": "2", "toolkit_version": "9.0"}
    path = raw_mcap(tmp_path / "future.mcap", [("/trial/instruction", T0_NS, {"text": "x"})], md)
    with pytest.raises(RecordingError, match="schema version 2; this toolkit reads up to 1"):
        open_trial(path)


def test_a_file_without_trial_metadata_is_not_a_trial(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    with pytest.raises(RecordingError, match="no 'trial' metadata record"):
        open_trial(path)
