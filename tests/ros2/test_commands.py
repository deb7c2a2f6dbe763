"""`nametk logs import-ros2` through the CLI: a run folder and its report, or a message and exit 1."""

from __future__ import annotations

from typer.testing import CliRunner

from tests.ros2.conftest import mapping_text, write_mapping
from toolkit.cli import app


def test_import_ros2_writes_a_run_and_reports_the_pairing(tmp_path, default_bags):
    bag = default_bags["sqlite3"]
    mapping = write_mapping(tmp_path, mapping_text())
    result = CliRunner().invoke(
        app,
        [
            "logs",
            "import-ros2",
            str(bag.path),
            "--map",
            str(mapping),
            "--out",
            str(tmp_path / "run"),
            "--no-progress",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "2 trials; depth already aligned to colour" in result.output
    assert "RGB-D pairing (tolerance 20 ms)" in result.output and "sha256" in result.output
    verified = CliRunner().invoke(app, ["logs", "verify", str(tmp_path / "run")])
    assert verified.exit_code == 0 and "3 passed, 0 failed" in verified.output


def test_import_ros2_names_a_missing_topic_and_exits_1(tmp_path, default_bags):
    bag = default_bags["mcap"]
    mapping = write_mapping(
        tmp_path, mapping_text().replace('joints = "/joint_states"', 'joints = "/arm/joints"')
    )
    result = CliRunner().invoke(
        app,
        [
            "logs",
            "import-ros2",
            str(bag.path),
            "--map",
            str(mapping),
            "--out",
            str(tmp_path / "run"),
            "--no-progress",
        ],
    )
    assert result.exit_code == 1
    assert "[robot] joints names /arm/joints, which the bag does not have" in result.output
    assert not (tmp_path / "run").exists()
