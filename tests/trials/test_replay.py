"""`nametk evaluate`: replaying recorded trials reproduces them; broken recordings are errors per file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.evaluate.evaluate import evaluate_run
from toolkit.evaluate.replay import ReplayConfig
from toolkit.trials.index import RUN_FILE, write_index
from toolkit.trials.records import TrialResult
from toolkit.trials.run import checkpoint_dirs


def _shipped_dirs() -> dict[str, Path]:
    from toolkit.trials.pipeline import parse_pipeline

    return checkpoint_dirs(parse_pipeline("", source="-"))


def _config(**changes: object) -> ReplayConfig:
    dirs = _shipped_dirs()
    return ReplayConfig(imdetr_dir=str(dirs["imdetr"]), matcher_dir=str(dirs["matcher"]), **changes)  # type: ignore[arg-type]


@pytest.fixture()
def run_copy(tmp_path: Path, named_right: tuple[Path, list[TrialResult]]) -> Path:
    run_dir, _ = named_right
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    write_index(copy)
    return copy


def test_replaying_an_unchanged_model_reproduces_the_recorded_outcomes(
    run_copy: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(Path(__file__).resolve().parents[2])  # the checkout, where the checkpoints are
    absolute = {model: str(folder.resolve()) for model, folder in _shipped_dirs().items()}
    # As `nametk run` keeps them: absolute, the replay's defaults.
    run_file = {"run_id": "r", "provenance": {"checkpoint_dirs": json.dumps(absolute)}}
    (run_copy / RUN_FILE).write_text(json.dumps(run_file), encoding="utf-8")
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
    # Folders under the working directory are named relative to it, so a committed report travels.
    shipped = {"imdetr": "toolkit/checkpoints/imdetr", "matcher": "toolkit/checkpoints/matcher"}
    assert json.loads(metrics["run"]["provenance"]["checkpoint_dirs"]) == shipped
    assert (metrics["scored"]["imdetr_dir"], metrics["scored"]["matcher_dir"]) == tuple(shipped.values())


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


def _rewrite(path: Path, *, drop_topic: str | None = None, schema_version: str | None = None) -> None:
    """Write the recording again through the mcap library, without a topic or with another schema_version
    (as another tool, or a newer toolkit, could have written it)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        messages = [(c, m) for _, c, m in reader.iter_messages() if c.topic != drop_topic]
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="test")
        schemas = summary.schemas.items()
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas}
        channel_ids = {
            c.id: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata
            )
            for c in summary.channels.values()
            if c.topic != drop_topic
        }
        for channel, message in messages:
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        for m in metadata:
            data = dict(m.metadata)
            if m.name == "trial" and schema_version is not None:
                data["schema_version"] = schema_version
            writer.add_metadata(m.name, data)
        for a in attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        writer.finish()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"drop_topic": "/ground_truth"}, "has no /ground_truth message"),
        ({"drop_topic": "/trial/outcome"}, "/trial/outcome"),
        ({"schema_version": "2"}, "trial schema version 2; this toolkit reads up to 1"),
    ],
)
def test_a_recording_missing_a_topic_or_of_a_newer_schema_is_an_error_for_that_file_only(
    run_copy: Path, change: dict[str, str], message: str
) -> None:
    _rewrite(run_copy / "trials" / "t0-w00.mcap", **change)
    table, metrics = evaluate_run(run_copy, run_copy / "eval", _config(), workers=1, progress=False)
    statuses = dict(zip(table["trial_id"], table["status"], strict=True))
    assert statuses == {"t0-name-cola_can": "evaluated", "t0-w00": "error"}
    (error,) = metrics["errors"]
    assert "t0-w00.mcap" in error["error"] and message in error["error"]


def test_an_ablation_evaluates_each_variant_into_one_table(run_copy: Path) -> None:

    config = _config()
    out = run_copy / "ablation"
    result = CliRunner().invoke(app, [
        "evaluate", str(run_copy), "--ablation", "matcher", "--out", str(out), "--workers", "1",
        "--no-progress", "--imdetr", config.imdetr_dir, "--matcher", config.matcher_dir,
    ])
    assert result.exit_code == 0, result.output
    table = json.loads((out / "ablation.json").read_text(encoding="utf-8"))
    assert [r["variant"] for r in table["rows"]] == ["ArcFace checkpoint", "frozen EfficientNet-Lite0"]
    assert all(r["condition"] == "with_naming" for r in table["rows"])
    assert table["rows"][1]["paired_vs_first"]["n"] == 1  # the one manipulation, paired across variants
    for variant in table["variants"]:
        metrics = json.loads((out / variant["folder"] / "metrics.json").read_text(encoding="utf-8"))
        assert metrics["usable"] == 2
    frozen = json.loads((out / "frozen_efficientnet_lite0" / "metrics.json").read_text(encoding="utf-8"))
    assert frozen["scored"]["checkpoints"]["matcher"] == "efficientnet-baseline"
    assert "| frozen EfficientNet-Lite0 | with_naming |" in (out / "ablation.md").read_text(encoding="utf-8")


def test_an_unknown_ablation_is_refused_by_name(run_copy: Path) -> None:
    config = _config()
    result = CliRunner().invoke(app, [
        "evaluate", str(run_copy), "--ablation", "colour", "--imdetr", config.imdetr_dir,
        "--matcher", config.matcher_dir,
    ])
    assert result.exit_code == 1 and "unknown ablation 'colour'" in result.output


def test_the_matchers_scorer_follows_the_run_unless_chosen(run_copy: Path) -> None:
    config = _config()
    models = ["--imdetr", config.imdetr_dir, "--matcher", config.matcher_dir, "--workers", "1",
              "--no-progress"]
    for scorer, expected in ((None, "cosine+colour"), ("svm", "svm")):
        out = run_copy / f"eval-{expected}"
        chosen = [] if scorer is None else ["--scorer", scorer]
        result = CliRunner().invoke(app, ["evaluate", str(run_copy), "--out", str(out), *models, *chosen])
        assert result.exit_code == 0, result.output
        scored = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["scored"]
        assert scored["match_scorer"] == expected
    refused = CliRunner().invoke(app, ["evaluate", str(run_copy), *models, "--scorer", "knn"])
    assert refused.exit_code == 1
    assert "--scorer must be one of svm, cosine, svm+colour, cosine+colour, got 'knn'" in refused.output


def test_a_run_recorded_before_the_scorer_setting_replays_with_the_svm(tmp_path: Path) -> None:
    from toolkit.evaluate.commands import _recorded_manipulation

    committed = Path(__file__).resolve().parents[2] / "reports" / "ci_run"
    assert "match_scorer" not in json.loads((committed / "run.json").read_text())["pipeline"]["manipulation"]
    assert _recorded_manipulation(committed).match_scorer == "svm"  # the only scorer when it was recorded
    imported = tmp_path / "imported"
    imported.mkdir()
    (imported / "run.json").write_text(json.dumps({"pipeline": {}, "provenance": {}}))
    assert _recorded_manipulation(imported).match_scorer == "cosine+colour"  # nothing of ours decided
