"""Rerun's own MCAP importer on a trial recorded by a real run (the recording tests check a written
one): images, calibration and transforms are mapped; depth, boxes and JSON are left to `nametk view`."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.view.conftest import Store, read_rrd
from toolkit.recording import open_trial, schema
from toolkit.view.serve import rerun_binary


def _entity(topic: str) -> str:
    """The importer's entity path of a topic (the topic, without the leading slash as read here)."""
    return topic.lstrip("/")


@pytest.fixture(scope="module")
def converted(recorded_trial: Path, tmp_path_factory: pytest.TempPathFactory) -> Store:
    out = tmp_path_factory.mktemp("convert") / "converted.rrd"
    subprocess.run(
        [
            str(rerun_binary()),
            "mcap",
            "convert",
            str(recorded_trial),
            "-o",
            str(out),
            "--application-id",
            "t",
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (store,) = read_rrd(out)
    return store


def test_rerun_maps_images_calibration_and_transforms(converted: Store, recorded_trial: Path) -> None:
    trial = open_trial(recorded_trial)
    for view, obs in trial.observations().items():
        rgb = converted.values(_entity(schema.rgb_topic(view)), "Image:buffer")
        assert bytes(rgb[0][0]) == obs.rgb.tobytes()
        k = np.array(
            converted.values(_entity(schema.calibration_topic(view)), "Pinhole:image_from_camera")[0][0]
        )
        intr = obs.intrinsics
        # Rerun's importer copies the ROS K as it is: half a pixel off Rerun's own pixel centres.
        np.testing.assert_allclose(k.reshape(3, 3).T[:2, 2], [intr.cx - 0.5, intr.cy - 0.5])
        film = converted.values(_entity(schema.execution_topic(view)), "EncodedImage:blob")
        assert len(film) == trial.topic_counts()[schema.execution_topic(view)]
    children = [c[0] for c in converted.values(_entity(schema.TF_TOPIC), "Transform3D:child_frame")]
    assert {f"camera_{v}" for v in trial.views()} | {"end_effector"} == set(children)


def test_rerun_leaves_depth_unscaled_and_json_undrawn(converted: Store, recorded_trial: Path) -> None:
    view = open_trial(recorded_trial).views()[0]
    depth = converted.columns(_entity(schema.depth_topic(view)))
    assert "Image:buffer" in depth and not any(c.startswith("DepthImage") for c in depth)
    for topic in (schema.PREDICTION_TOPIC, schema.GROUND_TRUTH_TOPIC, schema.OUTCOME_TOPIC):
        assert not any(c.startswith(("Boxes2D", "TextDocument")) for c in converted.columns(_entity(topic)))
