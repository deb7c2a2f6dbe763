"""`nametk evaluate`: replaying recorded trials reproduces them; broken recordings are errors per file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.evaluate.evaluate import evaluate_run
from toolkit.evaluate.replay import ReplayConfig
from toolkit.trials.index import write_index
from toolkit.trials.records import TrialResult
from toolkit.trials.run import checkpoint_dirs


def _config(**changes: object) -> ReplayConfig:
    from toolkit.trials.pipeline import parse_pipeline

    dirs = checkpoint_dirs(parse_pipeline("", source="-"))
    return ReplayConfig(imdetr_dir=str(dirs["imdetr"]), matcher_dir=str(dirs["matcher"]), **changes)  # type: ignore[arg-type]


@pytest.fixture()
def run_copy(tmp_path: Path, named_right: tuple[Path, list[TrialResult]]) -> Path:
    run_dir, _ = named_right
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    write_index(copy)
    return copy


def test_replaying_an_unchanged_model_reproduces_the_recorded_outcomes(run_copy: Path) -> None:
    table, metrics = evaluate_run(run_copy, run_copy / "eval", _config(), workers=1, progress=False)
    recorded = pd.read_parquet(run_copy / "trials.parquet").set_index("trial_id")
    assert set(table["status"]) == {"evaluated"}
    for row in table.itertuples():
        assert row.success == recorded.loc[row.trial_id, "success"], row.trial_id
        assert row.reason == recorded.loc[row.trial_id, "reason"]
        assert row.class_ok == recorded.loc[row.trial_id, "class_ok"]
        assert row.boxes_ok == recorded.loc[row.trial_id, "boxes_ok"]
        assert row.gt_source == "sim"
    assert metrics["rates"]["with_naming/manipulation"]["all"]["SR"]["k"] == 1
    assert (run_copy / "eval" / "metrics.json").is_file() and (run_copy / "eval" / "trials.parquet").is_file()


def test_fewer_memorised_views_are_a_replay_option(run_copy: Path) -> None:
    table, _ = evaluate_run(run_copy, run_copy / "eval1", _config(views=1), workers=1, progress=False)
    naming = table[table["kind"] == "naming"].iloc[0]
    assert naming["success"]  # one view of the can is enough here; the option reaches the memory
    assert naming["status"] == "evaluated"


def test_a_truncated_recording_is_an_error_for_that_file_only(run_copy: Path) -> None:
    manipulation = next((run_copy / "trials").glob("t0-w00.mcap"))
    data = manipulation.read_bytes()
    manipulation.write_bytes(data[: len(data) // 2])
    pipeline_free = ["--imdetr", _config().imdetr_dir, "--matcher", _config().matcher_dir]
    result = CliRunner().invoke(
        app,
        [
            "evaluate",
            str(run_copy),
            "--out",
            str(run_copy / "eval"),
            "--workers",
            "1",
            "--no-progress",
            *pipeline_free,
        ],
    )
    assert result.exit_code == 1
    assert "t0-w00.mcap" in result.output
    table = pd.read_parquet(run_copy / "eval" / "trials.parquet")
    statuses = dict(zip(table["trial_id"], table["status"], strict=True))
    assert statuses == {"t0-name-cola_can": "evaluated", "t0-w00": "error"}


def test_evaluate_refuses_a_folder_that_is_not_a_run(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["evaluate", str(tmp_path)])
    assert result.exit_code == 1 and "is not a run folder" in result.output


def test_a_sliver_of_a_proposal_does_not_stop_the_name_look_up(
    named_right: tuple[Path, list[TrialResult]],
) -> None:
    import dataclasses

    import numpy as np

    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.perception.proposals import Proposal
    from toolkit.recording.reader import open_trial
    from toolkit.trials.run import _models
    from toolkit.trials.system import System, perceive

    run_dir, (_, manipulation) = named_right
    log = open_trial(run_dir / manipulation.file)
    seen = perceive(log.observations()[manipulation.view])
    mask = np.zeros(seen.observation.depth_m.shape, bool)
    mask[223:225, 281:341] = True  # 60 x 2 px: a proposal a crop cannot be made of (seen in a run)
    sliver = Proposal((281.0, 223.0, 341.0, 225.0), mask, 0.1, int(mask.sum()))
    seen = dataclasses.replace(seen, proposals=(*seen.proposals, sliver))
    config = _config()
    imdetr, embedder = _models(config.imdetr_dir, config.matcher_dir)
    with ObjectMemory(run_dir / "memory" / "t0.sqlite") as memory:
        plan = System(imdetr, FewShotMatcher(embedder, memory)).plan(
            seen, log.json_messages("/trial/instruction")[0]["text"]
        )
    assert plan.problem == "" and plan.src is not None
    assert len(seen.proposals) - 1 not in plan.src.candidates
    recorded = log.json_messages("/trial/outcome")[0]["details"]["targets"]["src"]
    assert plan.src.proposal_index == recorded["proposal_index"]
