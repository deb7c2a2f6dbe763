"""verify_trial / verify_run: a complete trial passes; each kind of damage is named."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from tests.recording.conftest import T0_NS, Written, metadata, raw_mcap, write_trial
from toolkit.errors import RecordingError
from toolkit.recording import TrialWriter
from toolkit.recording.verify import verify_path, verify_run, verify_trial

_FULL_METADATA = {**metadata(), "schema_version": "1", "toolkit_version": "0.1.0"}
_MINIMAL = [
    ("/ground_truth", T0_NS, {"scene_id": "s"}),
    ("/trial/instruction", T0_NS + 1, {"text": "x"}),
    ("/imdetr/prediction", T0_NS + 2, {"view": "front", "instruction_class": "naming-object", "phrases": []}),
    ("/trial/outcome", T0_NS + 3, {"success": False, "reason": "no", "executed": False}),
]


def test_a_complete_trial_passes(trial: Written) -> None:
    result = verify_trial(trial.path)
    assert result.ok, result.problems
    assert result.counts["/robot/joint_states"] == len(trial.joint_states)


def test_a_minimal_naming_trial_passes(tmp_path: Path) -> None:
    path = raw_mcap(tmp_path / "n.mcap", _MINIMAL, {**_FULL_METADATA, "kind": "naming"})
    assert verify_trial(path).ok, verify_trial(path).problems


@pytest.mark.parametrize(
    ("messages", "problem"),
    [
        ([m for m in _MINIMAL if m[0] != "/ground_truth"], "no /ground_truth"),
        ([m for m in _MINIMAL if m[0] != "/imdetr/prediction"], "no /imdetr/prediction"),
        (_MINIMAL[:-1], "no /trial/outcome"),
        (
            [*_MINIMAL, ("/trial/outcome", T0_NS + 4, {"success": True, "reason": "again"})],
            "2 messages on /trial/outcome",
        ),
        ([*_MINIMAL, ("/memory/events", T0_NS + 9, {"event": "late"})], "not the last message"),
        ([_MINIMAL[1], _MINIMAL[0], *_MINIMAL[2:]], None),  # different topics: each is in order
        (
            [*_MINIMAL[:2], ("/trial/instruction", T0_NS, {"text": "y"}), *_MINIMAL[2:]],
            "earlier than the one before",
        ),
        ([("/trial/instruction", T0_NS, {"words": "x"}), *_MINIMAL[:1], *_MINIMAL[2:]], "lacks text"),
    ],
)
def test_damage_is_named(tmp_path: Path, messages: list, problem: str | None) -> None:  # type: ignore[type-arg]
    result = verify_trial(raw_mcap(tmp_path / "d.mcap", messages, {**_FULL_METADATA, "kind": "naming"}))
    if problem is None:
        assert result.ok, result.problems
    else:
        assert not result.ok
        assert any(problem in p for p in result.problems), result.problems


def test_an_executed_manipulation_trial_needs_joint_states_and_film(tmp_path: Path) -> None:
    messages = [
        *_MINIMAL[:-1],
        ("/trial/outcome", T0_NS + 3, {"success": True, "reason": "ok", "executed": True}),
    ]
    result = verify_trial(raw_mcap(tmp_path / "m.mcap", messages, _FULL_METADATA))
    assert "executed manipulation trial without /robot/joint_states" in result.problems
    assert "executed manipulation trial without /execution/{view}/image" in result.problems


def test_metadata_problems_are_named(tmp_path: Path) -> None:
    bad = {k: v for k, v in _FULL_METADATA.items() if k != "git_commit"}
    result = verify_trial(raw_mcap(tmp_path / "m.mcap", _MINIMAL, {**bad, "kind": "dance"}))
    assert "metadata lacks git_commit" in result.problems
    assert any("metadata kind 'dance'" in p for p in result.problems)


def test_rgb_without_depth_or_calibration_fails(tmp_path: Path) -> None:
    from dataclasses import replace

    import numpy as np

    from tests.recording.conftest import observation
    from toolkit.recording import schema

    path = tmp_path / "v.mcap"
    obs = observation("front", np.random.default_rng(0), T0_NS)
    with TrialWriter(path, metadata=metadata()) as w:
        # Only the rgb half of an observation, through the writer's internals.
        w._proto(
            schema.rgb_topic("front"), w._raw_image("camera_front", T0_NS, obs.rgb, "rgb8", 3), T0_NS, True
        )
        small = replace(obs, view="left")
        w.observation(small)
    result = verify_trial(path)
    assert "/camera/front/rgb has no /camera/front/depth" in result.problems
    assert "/camera/front/rgb has no /camera/front/calibration" in result.problems


def test_a_truncated_file_fails_with_a_clear_problem(trial: Written, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial.path.read_bytes()[: trial.path.stat().st_size // 2])
    result = verify_trial(cut)
    assert not result.ok and "truncated MCAP" in result.problems[0] and "recover" in result.problems[0]


def _run(tmp_path: Path, statuses: dict[str, str]) -> Path:
    run = tmp_path / "run"
    (run / "trials").mkdir(parents=True)
    rows = []
    for name, status in statuses.items():
        if status != "missing":
            write_trial(run / "trials" / f"{name}.mcap", steps=3, views=("front",))
        rows.append(
            {
                "file": f"trials/{name}.mcap",
                "status": "finished" if status == "missing" else status,
                "kind": "manipulation",
                "condition": "with_naming",
                "success": True,
            }
        )
    pd.DataFrame(rows).to_parquet(run / "trials.parquet")
    return run


def test_a_run_passes_when_every_trial_does(tmp_path: Path) -> None:
    results = verify_run(_run(tmp_path, {"t0": "finished", "t1": "finished"}))
    assert [r.path.name for r in results] == ["trials.parquet", "t0.mcap", "t1.mcap"]
    assert all(r.ok for r in results), [r.problems for r in results]


def test_a_run_index_must_match_its_files(tmp_path: Path) -> None:
    run = _run(tmp_path, {"t0": "finished", "t1": "missing"})
    write_trial(run / "trials" / "stray.mcap", steps=1, views=("front",))
    index = verify_run(run)[0]
    assert not index.ok
    assert "finished trial trials/t1.mcap has no file" in index.problems
    assert "trials/stray.mcap is not in the index" in index.problems


def test_verify_path_takes_files_and_dirs(trial: Written, tmp_path: Path) -> None:
    assert [r.path for r in verify_path(trial.path)] == [trial.path]
    with pytest.raises(RecordingError, match="no such file"):
        verify_path(tmp_path / "nothing")
    with pytest.raises(RecordingError, match="not a run directory"):
        verify_path(tmp_path)
