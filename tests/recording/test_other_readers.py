"""Readers we did not write accept our files: Rerun's MCAP importer and Foxglove's TypeScript reader."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.recording.conftest import VIEWS, Written, isolated_env
from toolkit.recording import schema

JS_DIR = Path(__file__).parent / "js"


def _rerun_binary() -> Path:
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.is_file():
        pytest.skip(f"no rerun next to {sys.executable} (pip install rerun-sdk)")
    return rerun


@pytest.fixture(scope="module")
def rrd_columns(trial: Written, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, list[Any]]]:
    """entity path -> column name -> values, of `rerun mcap convert` on the trial."""
    tmp = tmp_path_factory.mktemp("rerun")
    out = tmp / "trial.rrd"
    subprocess.run(
        [
            str(_rerun_binary()),
            "mcap",
            "convert",
            str(trial.path),
            "-o",
            str(out),
            "--application-id",
            "test",
        ],
        check=True,
        capture_output=True,
        env=isolated_env(tmp / "home"),
        timeout=120,
    )
    code = (
        "import json, sys, rerun.chunk as rc\n"
        "out = {}\n"
        "for chunk in rc.RrdReader(sys.argv[1]).stream().to_chunks():\n"
        "    batch = chunk.to_record_batch()\n"
        "    cols = out.setdefault(str(chunk.entity_path), {})\n"
        "    for name in batch.schema.names:\n"
        "        if ':' in name:\n"
        "            cols.setdefault(name, []).extend(batch.column(name).to_pylist())\n"
        "print(json.dumps(out, default=str))\n"
    )
    # A child process: Rerun's reader stays out of the test process and its home stays in tmp.
    done = subprocess.run(
        [sys.executable, "-c", code, str(out)],
        check=True,
        capture_output=True,
        text=True,
        env=isolated_env(tmp / "home"),
        timeout=120,
    )
    columns: dict[str, dict[str, list[Any]]] = json.loads(done.stdout)
    return columns


def test_rerun_maps_images_to_image_and_encoded_image(rrd_columns: dict, trial: Written) -> None:  # type: ignore[type-arg]
    for obs in trial.observations:
        rgb = rrd_columns[schema.rgb_topic(obs.view)]
        assert "Image:buffer" in rgb and "Image:format" in rgb
        assert bytes(rgb["Image:buffer"][0][0]) == obs.rgb.tobytes()
        assert "Image:buffer" in rrd_columns[schema.depth_topic(obs.view)]
    film = rrd_columns[schema.execution_topic("front")]
    assert "EncodedImage:blob" in film and len(film["EncodedImage:blob"]) == len(trial.frames)


def test_rerun_maps_calibration_to_pinhole(rrd_columns: dict, trial: Written) -> None:  # type: ignore[type-arg]
    for obs in trial.observations:
        pinhole = rrd_columns[schema.calibration_topic(obs.view)]
        k = np.array(pinhole["Pinhole:image_from_camera"][0][0]).reshape(3, 3).T  # column major
        intr = obs.intrinsics
        np.testing.assert_allclose(k, [[intr.fx, 0, intr.cx - 0.5], [0, intr.fy, intr.cy - 0.5], [0, 0, 1]])
        assert pinhole["Pinhole:resolution"][0][0] == [intr.width, intr.height]
        assert pinhole["Pinhole:parent_frame"][0] == [f"camera_{obs.view}"]


def test_rerun_maps_tf_to_transform3d(rrd_columns: dict, trial: Written) -> None:  # type: ignore[type-arg]
    tf = rrd_columns[schema.TF_TOPIC]
    children = [c[0] for c in tf["Transform3D:child_frame"]]
    assert children[: len(VIEWS)] == [f"camera_{v}" for v in VIEWS]
    assert children.count("end_effector") == len(trial.end_effector)
    np.testing.assert_allclose(
        tf["Transform3D:translation"][0][0], trial.observations[0].world_from_camera[:3, 3]
    )


def test_rerun_keeps_metadata_and_attachments(rrd_columns: dict) -> None:  # type: ignore[type-arg]
    assert "/__mcap_metadata" in rrd_columns and "/__mcap_attachments" in rrd_columns


@pytest.fixture(scope="module")
def js_read(trial: Written) -> dict[str, Any]:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    if not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip(f"no {JS_DIR / 'node_modules'}: run `bash .ci/setup` (npm ci in {JS_DIR})")
    done = subprocess.run(
        [node, str(JS_DIR / "read_mcap.mjs"), str(trial.path)],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    result: dict[str, Any] = json.loads(done.stdout)
    return result


def test_foxglove_reader_counts_every_topic(js_read: dict, trial: Written) -> None:  # type: ignore[type-arg]
    from toolkit.recording import open_trial

    log = open_trial(trial.path)
    assert js_read["counts"] == log.topic_counts()
    assert int(js_read["message_count"]) == log.message_count
    assert js_read["metadata"]["trial"] == log.metadata
    assert js_read["attachments"]["pipeline.toml"] == trial.attachments["pipeline.toml"].decode()
    assert js_read["schemas"][schema.rgb_topic("front")] == "foxglove.RawImage"
    assert js_read["encodings"][schema.JOINT_STATES_TOPIC] == "json"


def test_foxglove_reader_decodes_raw_images(js_read: dict, trial: Written) -> None:  # type: ignore[type-arg]
    obs = trial.observations[0]
    rgb = js_read["first"][schema.rgb_topic(obs.view)]
    assert int(rgb["log_time_ns"]) == obs.time_ns
    sample = rgb["sample"]
    assert (sample["width"], sample["height"], sample["encoding"]) == (64, 48, "rgb8")
    assert sample["step"] == 64 * 3 and sample["frame_id"] == "camera_front"
    flat = obs.rgb.reshape(-1)
    assert sample["data"]["length"] == flat.size
    assert sample["data"]["head"] == flat[:16].tolist() and sample["data"]["tail"] == flat[-16:].tolist()
    depth = js_read["first"][schema.depth_topic(obs.view)]["sample"]
    mm = schema.depth_to_mm(obs.depth_m).reshape(-1)
    assert depth["encoding"] == "16UC1"
    assert depth["data"]["head"][:2] == [int(mm[0]) & 0xFF, int(mm[0]) >> 8]
    assert (
        int(js_read["first"][schema.rgb_topic(obs.view)]["sample"]["timestamp"]["seconds"])
        == obs.time_ns // 10**9
    )


def test_foxglove_reader_decodes_calibration_and_json(js_read: dict, trial: Written) -> None:  # type: ignore[type-arg]
    obs = trial.observations[0]
    calib = js_read["first"][schema.calibration_topic(obs.view)]["sample"]
    intr = obs.intrinsics
    assert calib["K"] == [intr.fx, 0, intr.cx - 0.5, 0, intr.fy, intr.cy - 0.5, 0, 0, 1]
    assert (calib["width"], calib["height"], calib["distortion_model"]) == (64, 48, "plumb_bob")
    joint = js_read["first"][schema.JOINT_STATES_TOPIC]["sample"]
    js = trial.joint_states[0]
    assert joint["stamp"] == schema.stamp(js.time_ns)
    assert joint["positions"] == list(js.positions)
    pose = js_read["first"][schema.pose_topic(obs.view)]["sample"]
    assert pose["world_from_camera"] == obs.world_from_camera.tolist()
