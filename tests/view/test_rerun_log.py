"""A recorded trial as Rerun archetypes, read back from the .rrd with Rerun's own reader."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest

from tests.recording.conftest import VIEWS, write_trial
from tests.view.conftest import Store, read_rrd
from toolkit.model.predict_command import TYPE_COLOURS
from toolkit.recording import open_trial, schema
from toolkit.sim.cameras import Intrinsics
from toolkit.view import entities
from toolkit.view.rerun_log import TrialHeader, log_trial, read_header, world_points

TIME = entities.LOG_TIME


def _save(trial_path: Path, out: Path, **options: int) -> Store:
    import rerun as rr

    trial = open_trial(trial_path)
    header = read_header(trial)
    rec = rr.RecordingStream("test", recording_id=uuid.uuid4(), send_properties=False)
    rec.save(out)
    rec.send_recording_name(header.label)
    log_trial(rec, trial, header, **options)
    rec.flush()
    rec.disconnect()
    (store,) = read_rrd(out)
    return store


@pytest.fixture(scope="module")
def saved(recorded_trial: Path, tmp_path_factory: pytest.TempPathFactory) -> Store:
    return _save(recorded_trial, tmp_path_factory.mktemp("rrd") / "trial.rrd")


@pytest.fixture(scope="module")
def header(recorded_trial: Path) -> TrialHeader:
    return read_header(open_trial(recorded_trial))


def _rgba(colour: tuple[int, int, int]) -> int:
    r, g, b = colour
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def test_the_header_names_the_trial_from_its_file(header: TrialHeader, recorded_trial: Path) -> None:
    trial = open_trial(recorded_trial)
    (outcome,) = trial.json_messages(schema.OUTCOME_TOPIC)
    assert header.trial_id == trial.metadata["trial_id"] == recorded_trial.stem
    assert header.condition == "without_naming" and header.kind == "manipulation"
    assert header.views == (header.model_view,), "a manipulation trial records the instruction's view"
    expected = "success" if outcome["success"] else f"failed: {outcome['reason']}"
    assert header.label == f"{header.trial_id} · without_naming · {expected}"


def test_each_camera_has_its_pinhole_under_the_exact_pose(saved: Store, recorded_trial: Path) -> None:
    obs = open_trial(recorded_trial).observations()
    for view, o in obs.items():
        cam = entities.camera(view)
        assert {
            "Pinhole:image_from_camera",
            "Transform3D:translation",
            "Transform3D:mat3x3",
        } <= saved.columns(cam)
        (k,) = saved.values(cam, "Pinhole:image_from_camera")[0:1]
        # Column major; the toolkit's K unchanged: pixel centres at +0.5 in both.
        np.testing.assert_allclose(np.array(k[0]).reshape(3, 3).T, o.intrinsics.matrix(), rtol=1e-6)
        assert saved.values(cam, "Pinhole:resolution")[0] == [[o.intrinsics.width, o.intrinsics.height]]
        t = saved.values(cam, "Transform3D:translation")[0][0]
        r = np.array(saved.values(cam, "Transform3D:mat3x3")[0][0]).reshape(3, 3).T
        np.testing.assert_allclose(t, o.world_from_camera[:3, 3], atol=1e-6)
        np.testing.assert_allclose(r, o.world_from_camera[:3, :3], atol=1e-6)


def test_rgb_is_lossless_and_depth_is_millimetres_with_meter_1000(saved: Store, recorded_trial: Path) -> None:
    import cv2

    for view, o in open_trial(recorded_trial).observations().items():
        (time_ns, blob), *_ = saved.rows(entities.rgb(view), "EncodedImage:blob", TIME)
        assert time_ns == o.time_ns, "on the recording's own clock"
        assert saved.values(entities.rgb(view), "EncodedImage:media_type")[0] == ["image/png"]
        png = cv2.imdecode(np.frombuffer(bytes(blob[0]), np.uint8), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(cv2.cvtColor(png, cv2.COLOR_BGR2RGB), o.rgb)
        depth = entities.depth(view)
        assert saved.values(depth, "DepthImage:meter") == [[1000.0]]
        buffer = np.frombuffer(bytes(saved.values(depth, "DepthImage:buffer")[0][0]), "<u2")
        np.testing.assert_array_equal(buffer.reshape(o.depth_m.shape), schema.depth_to_mm(o.depth_m))


def test_predicted_and_true_boxes_are_labelled_and_coloured_by_entity_type(
    saved: Store, header: TrialHeader, recorded_trial: Path
) -> None:
    trial = open_trial(recorded_trial)
    (prediction,) = trial.json_messages(schema.PREDICTION_TOPIC)[-1:]
    view = header.model_view
    phrases = [p for p in prediction["phrases"] if p["box_xyxy"] is not None]
    labels = saved.values(entities.predicted_boxes(view), "Boxes2D:labels")[-1]
    colours = saved.values(entities.predicted_boxes(view), "Boxes2D:colors")[-1]
    assert labels == [f"{p['entity_type']} '{p['text']}' {p['score']:.2f}" for p in phrases]
    assert colours == [_rgba(TYPE_COLOURS[p["entity_type"]]) for p in phrases]
    centres = np.array(saved.values(entities.predicted_boxes(view), "Boxes2D:centers")[-1])
    boxes = np.array([p["box_xyxy"] for p in phrases])
    np.testing.assert_allclose(centres, (boxes[:, :2] + boxes[:, 2:]) / 2, rtol=1e-6)
    (truth,) = trial.json_messages(schema.GROUND_TRUTH_TOPIC)
    names = {o["index"]: o["catalog_id"] for o in truth["views"][view]}
    src, dst = truth["instruction"]["src_index"], truth["instruction"]["dst_index"]
    ((time_ns, true_labels),) = saved.rows(entities.truth_boxes(view), "Boxes2D:labels", TIME)
    assert true_labels == [f"truth src: {names[src]}", f"truth dst: {names[dst]}"]
    assert time_ns == trial.observations()[view].time_ns, "the truth shows with the image it describes"
    proposals = saved.values(entities.proposal_boxes(view), "Boxes2D:labels")[-1]
    assert proposals == [f"#{i}" for i in range(len(prediction["proposals_xyxy"]))]


def test_instruction_class_and_outcome_are_text(
    saved: Store, header: TrialHeader, recorded_trial: Path
) -> None:
    trial = open_trial(recorded_trial)
    (instruction,) = saved.values(entities.INSTRUCTION, "TextDocument:text")
    assert header.instruction in instruction[0] and header.instruction
    (prediction,) = trial.json_messages(schema.PREDICTION_TOPIC)[-1:]
    assert (
        f"**{prediction['instruction_class']}**" in saved.values(entities.IMDETR, "TextDocument:text")[-1][0]
    )
    outcome = saved.values(entities.OUTCOME, "TextDocument:text")[-1][0]
    assert ("SUCCESS" if header.outcome and header.outcome["success"] else "FAILED") in outcome
    summary = saved.values(entities.SUMMARY, "TextDocument:text")
    assert len(summary) == 1 and header.label.split(" · ")[0] in summary[0][0]
    assert saved.name == header.label


def test_joint_states_matcher_and_end_effector_are_time_series(saved: Store, recorded_trial: Path) -> None:
    trial = open_trial(recorded_trial)
    joints = list(trial.messages([schema.JOINT_STATES_TOPIC]))
    rows = saved.rows(entities.JOINT_POSITIONS, "Scalars:scalars", TIME)
    assert [t for t, _ in rows] == [m.log_time_ns for m in joints]
    assert rows[5][1] == pytest.approx(joints[5].data["positions"])
    assert saved.values(entities.JOINT_POSITIONS, "SeriesLines:names")[0] == [
        n.split(":")[-1] for n in joints[0].data["names"]
    ]
    velocities = saved.values(entities.JOINT_VELOCITIES, "Scalars:scalars")
    assert velocities[-1] == pytest.approx(joints[-1].data["velocities"])
    ee = [
        (m.log_time_ns, tf)
        for m in trial.messages([schema.TF_TOPIC])
        for tf in m.data
        if tf.child_frame_id == schema.END_EFFECTOR_FRAME
    ]
    translations = saved.rows(entities.END_EFFECTOR, "Transform3D:translation", TIME)
    assert len(translations) == len(ee) > 0
    np.testing.assert_allclose(translations[-1][1][0], ee[-1][1].translation_m, atol=1e-6)
    assert saved.values(entities.END_EFFECTOR, "TransformAxes3D:axis_length")
    scores = trial.json_messages(schema.SCORES_TOPIC)
    if scores:  # without naming the matcher only runs for names: none in this run
        assert any(
            saved.columns(e) >= {"Scalars:scalars"}
            for e in saved.batches
            if e.startswith(entities.MATCHER_PLOTS)
        )


def test_points_lie_in_the_world_frame_and_the_film_keeps_its_jpegs(
    saved: Store, header: TrialHeader, recorded_trial: Path
) -> None:
    view = header.model_view
    (positions,) = saved.values(entities.points(view), "Points3D:positions")
    pts = np.array(positions)
    assert 1000 < len(pts) <= 160 * 120
    # The table top is z = 0 and fills most of the view: in the world frame, most points lie on it.
    assert np.mean(np.abs(pts[:, 2]) < 0.002) > 0.5
    trial = open_trial(recorded_trial)
    film = list(trial.messages([schema.execution_topic(view)], decode=False))
    blobs = saved.rows(entities.execution(view), "EncodedImage:blob", TIME)
    assert [t for t, _ in blobs] == [m.log_time_ns for m in film]
    decoded = next(iter(trial.messages([schema.execution_topic(view)]))).data
    import cv2

    first = cv2.imdecode(np.frombuffer(bytes(blobs[0][1][0]), np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(cv2.cvtColor(first, cv2.COLOR_BGR2RGB), decoded)


def test_timelines_are_the_log_time_and_the_time_since_the_trial_start(
    saved: Store, header: TrialHeader
) -> None:
    import pyarrow as pa

    (batch,) = saved.batches[entities.rgb(header.model_view)]
    log_time = batch.column(entities.LOG_TIME).cast(pa.int64()).to_pylist()[0]
    trial_time = batch.column(entities.TRIAL_TIME).cast(pa.int64()).to_pylist()[0]
    assert log_time - trial_time == header.start_time_ns
    assert "log_tick" not in batch.schema.names, "the SDK's own timelines say when the file was converted"


def test_world_points_back_project_through_pixel_centres() -> None:
    intr = Intrinsics(width=8, height=6, fx=10.0, fy=12.0, cx=4.0, cy=3.0)
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 3.0]
    depth = np.full((6, 8), 2.0, np.float32)
    depth[0, 0] = 0.0
    rgb = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    pts, colours = world_points(depth, intr, pose, rgb, stride=2)
    assert len(pts) == 3 * 4 - 1, "no reading, no point"
    cam = pts - pose[:3, 3]
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    # Kept pixels (every 2nd from 0, minus (0, 0)) project back onto their centres.
    expected = [(x + 0.5, y + 0.5) for y in range(0, 6, 2) for x in range(0, 8, 2)][1:]
    np.testing.assert_allclose(np.stack([u, v], axis=1), expected, atol=1e-5)
    np.testing.assert_array_equal(colours, rgb[::2, ::2].reshape(-1, 3)[1:])


def test_a_four_view_trial_with_sparse_payloads_logs_every_view(tmp_path: Path) -> None:
    written = write_trial(tmp_path / "t.mcap")
    store = _save(written.path, tmp_path / "t.rrd", point_stride=2)
    for obs in written.observations:
        assert "DepthImage:meter" in store.columns(entities.depth(obs.view))
        assert store.values(entities.points(obs.view), "Points3D:positions")
    assert {entities.camera(v) for v in VIEWS} <= set(store.batches)
    assert store.values(entities.matcher_plot("scores"), "Scalars:scalars") == [[0.25, 0.75]]
    assert any("memory lookup" in line[0] for line in store.values(entities.EVENTS, "TextLog:text"))


def test_point_stride_must_be_positive(recorded_trial: Path) -> None:
    trial = open_trial(recorded_trial)
    with pytest.raises(ValueError, match="point_stride"):
        log_trial(None, trial, read_header(trial), point_stride=0)  # type: ignore[arg-type]


def test_a_second_look_clears_the_boxes_of_the_first(tmp_path: Path) -> None:
    from tests.recording.conftest import T0_NS, metadata, observation
    from toolkit.recording import TrialWriter

    rng = np.random.default_rng(3)
    phrase = {"text": "the mug", "entity_type": "src", "score": 0.9, "box_xyxy": [1.0, 2.0, 20.0, 30.0]}
    with TrialWriter(tmp_path / "again.mcap", metadata=metadata()) as w:
        w.observation(observation("front", rng, T0_NS))
        w.json(
            schema.PREDICTION_TOPIC,
            {"view": "front", "instruction_class": "pick-and-place", "phrases": [phrase]},
            T0_NS + 1,
        )
        w.observation(observation("front", rng, T0_NS + 1_000_000))
        w.json(schema.OUTCOME_TOPIC, {"success": False, "reason": "grasp failed"}, T0_NS + 2_000_000)
    store = _save(tmp_path / "again.mcap", tmp_path / "again.rrd")
    boxes = entities.predicted_boxes("front")
    assert [t for t, _ in store.rows(boxes, "Boxes2D:labels", TIME)] == [T0_NS + 1]
    assert [t for t, _ in store.rows(boxes, "Clear:is_recursive", TIME)] == [T0_NS + 1_000_000]
    assert len(store.values(entities.points("front"), "Points3D:positions")) == 2
    truth_less = store.columns(entities.truth_boxes("front"))
    assert not truth_less, "no /ground_truth, no true boxes"
