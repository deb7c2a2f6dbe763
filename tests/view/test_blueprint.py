"""The blueprint sent with each trial's recording lays out its views."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.recording.conftest import VIEWS, write_trial
from tests.view.conftest import Store, read_rrd
from toolkit.recording import open_trial
from toolkit.view import entities
from toolkit.view.blueprint import application_id
from toolkit.view.playback import save_rrd, trial_sources
from toolkit.view.rerun_log import TrialHeader, read_header


def _views(blueprint: Store) -> dict[str, tuple[str, str]]:
    """display name -> (view class, space origin) of every view in a blueprint store."""
    out = {}
    for entity in blueprint.batches:
        names = blueprint.values(entity, "ViewBlueprint:display_name")
        if names:
            kind = blueprint.values(entity, "ViewBlueprint:class_identifier")[0][0]
            origin = blueprint.values(entity, "ViewBlueprint:space_origin")[0][0]
            out[names[0][0]] = (kind, origin)
    return out


def _saved(trial_path: Path, out: Path) -> tuple[TrialHeader, Store]:
    save_rrd(trial_sources(trial_path), out)
    (blueprint,) = read_rrd(out, blueprints=True)
    return read_header(open_trial(trial_path)), blueprint


@pytest.fixture(scope="module")
def recorded(recorded_trial: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[TrialHeader, Store]:
    return _saved(recorded_trial, tmp_path_factory.mktemp("bp") / "trial.rrd")


def test_the_instruction_view_leads_and_3d_plots_and_text_follow(recorded: tuple[TrialHeader, Store]) -> None:
    header, blueprint = recorded
    views = _views(blueprint)
    model = header.model_view
    assert blueprint.application_id == application_id(header) == f"nametk manipulation: {model} view"
    assert views[f"{model}: the instruction's view"] == ("2D", entities.camera(model))
    assert views[f"{model} depth"] == ("2D", entities.camera(model))
    assert views[f"{model} execution"] == ("2D", entities.execution(model))
    assert views["3D"] == ("3D", entities.WORLD)
    assert views["joint positions"] == ("TimeSeries", entities.JOINT_POSITIONS)
    assert views["joint velocities"] == ("TimeSeries", entities.JOINT_VELOCITIES)
    for name, origin in (
        ("instruction", entities.INSTRUCTION),
        ("outcome", entities.OUTCOME),
        ("I-MDETR", entities.IMDETR),
        ("summary", entities.SUMMARY),
    ):
        assert views[name] == ("TextDocument", origin)
    assert views["events"] == ("TextLog", entities.EVENTS)
    assert views["matcher scores"] == ("TimeSeries", entities.MATCHER_PLOTS), "empty without names"
    assert blueprint.values("time_panel", "TimePanelBlueprint:timeline") == [[entities.LOG_TIME]]


def test_the_image_views_leave_depth_to_its_own_view(recorded: tuple[TrialHeader, Store]) -> None:
    _, blueprint = recorded
    queries = [q for e in blueprint.batches for q in blueprint.values(e, "ViewContents:query")]
    assert ["+ $origin/**", "- $origin/depth"] in queries and ["+ $origin/depth"] in queries


def test_a_trial_with_four_views_shows_the_other_three_and_the_matcher(tmp_path: Path) -> None:
    written = write_trial(tmp_path / "t.mcap")
    header, blueprint = _saved(written.path, tmp_path / "t.rrd")
    views = _views(blueprint)
    assert header.model_view == VIEWS[0], "no instruction view recorded: the first view"
    assert application_id(header) == f"nametk manipulation: {VIEWS[0]} view [{' '.join(VIEWS[1:])}]"
    for view in VIEWS[1:]:
        assert views[view] == ("2D", entities.camera(view))


def test_one_blueprint_per_application_id(recorded_run: Path, tmp_path: Path) -> None:
    sources = trial_sources(recorded_run) * 2
    save_rrd(sources, tmp_path / "run.rrd")
    apps = sorted({application_id(read_header(open_trial(s.path))) for s in sources})
    assert sorted(b.application_id for b in read_rrd(tmp_path / "run.rrd", blueprints=True)) == apps
    assert len(read_rrd(tmp_path / "run.rrd")) == len(sources)
