"""`nametk evaluate` on an imported run: no simulator truth, so every trial is unscorable, never guessed."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from tests.ros2.conftest import mapping_text, write_mapping
from toolkit.cli import app
from toolkit.ros2.importer import import_bags
from toolkit.ros2.mapping import load_mapping


@pytest.mark.slow  # loads the shipped models: ~25 s on loaded cores
def test_evaluate_reports_sr_unknown_for_trials_nobody_judged(tmp_path, default_bags):
    import pandas as pd

    bag = default_bags["mcap"]
    import_bags([bag.path], load_mapping(write_mapping(tmp_path, mapping_text())), tmp_path / "run")
    result = CliRunner().invoke(
        app,
        [
            "evaluate",
            str(tmp_path / "run"),
            "--out",
            str(tmp_path / "eval"),
            "--workers",
            "1",
            "--no-progress",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "with_naming/naming" in result.output and "1 unknown" in result.output
    table = pd.read_parquet(tmp_path / "eval" / "trials.parquet")
    assert len(table) == 2 and set(table["gt_source"]) == {"none"}
    for column in ("success", "class_ok", "phrases_ok", "boxes_ok"):
        assert table[column].isna().all(), column
    assert set(table["reason"]) == {"no ground truth"}


def test_a_trial_without_truth_is_replayed_as_unscorable_and_counted_unknown(tmp_path, default_bags):
    """The replay's per-trial rule, without loading models: no /ground_truth, so no system is consulted
    (none is given) and the metrics count the trial's SR as unknown."""
    import pandas as pd

    from toolkit.evaluate.metrics import compute_metrics
    from toolkit.evaluate.replay import _replay_file

    bag = default_bags["mcap"]
    import_bags([bag.path], load_mapping(write_mapping(tmp_path, mapping_text())), tmp_path / "run")
    rows = [
        _replay_file(tmp_path / "run" / "trials" / f"bag-t00{i}.mcap", kind, None, {}, None)  # type: ignore[arg-type]
        for i, kind in enumerate(("naming", "manipulation"))
    ]
    assert [r["success"] for r in rows] == [None, None] and {r["gt_source"] for r in rows} == {"none"}
    metrics = compute_metrics(pd.DataFrame(rows))
    for key in ("with_naming/naming", "with_naming/manipulation"):
        assert metrics["rates"][key]["all"]["sr_unknown"] == 1
        assert metrics["rates"][key]["all"]["SR"]["n"] == 0 and metrics["rates"][key]["all"]["ICR"]["n"] == 0
    assert metrics["errors"] == []


def test_the_report_of_a_paper_procedure_run_puts_table_ii_beside_ours(tmp_path, default_bags):
    import json

    import pandas as pd

    from toolkit.evaluate.metrics import compute_metrics
    from toolkit.evaluate.replay import _replay_file
    from toolkit.report.build import Evaluation, build_report
    from toolkit.report.document import Heading, Table

    bag = default_bags["mcap"]
    text = mapping_text(procedure='"paper_real_robot"')
    import_bags([bag.path], load_mapping(write_mapping(tmp_path, text)), tmp_path / "run")
    rows = [
        _replay_file(tmp_path / "run" / "trials" / f"bag-t00{i}.mcap", kind, None, {}, None)  # type: ignore[arg-type]
        for i, kind in enumerate(("naming", "manipulation"))
    ]
    metrics = {**compute_metrics(pd.DataFrame(rows)), "run": {"run_dir": str(tmp_path / "run")}}
    report = build_report(Evaluation(tmp_path, pd.DataFrame(rows), json.loads(json.dumps(metrics))))
    blocks = list(report.blocks)
    at = next(i for i, b in enumerate(blocks) if isinstance(b, Heading) and "Table II" in b.text)
    table = blocks[at + 1]
    assert isinstance(table, Table)
    assert table.rows[0] == ("ours", "-", "-") and table.rows[1] == ("paper", "95.0 (19/20)", "45.0 (9/20)")
