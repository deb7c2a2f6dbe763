"""A run's trials, one recording each, into one .rrd; bad files are reported and the rest go through."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from tests.recording.conftest import metadata, raw_mcap
from tests.view.conftest import read_rrd
from toolkit.errors import RecordingError
from toolkit.recording import open_trial
from toolkit.view import entities
from toolkit.view.blueprint import application_id
from toolkit.view.playback import TrialSource, play, save_rrd, trial_sources
from toolkit.view.rerun_log import read_header
from toolkit.view.serve import rerun_binary

T0_NS = 1_760_000_000_000_000_000


@pytest.fixture(scope="module")
def run_with_bad_files(recorded_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The recorded run plus a truncated copy of a trial, a file that is not MCAP, and a finished
    trial file whose joint states lose their positions half-way (it opens, then fails), each with a
    row in the index."""
    run = tmp_path_factory.mktemp("bad") / "run"
    shutil.copytree(recorded_run, run)
    data = sorted((run / "trials").glob("*.mcap"))[0].read_bytes()
    (run / "trials" / "cut.mcap").write_bytes(data[: len(data) // 2])
    (run / "trials" / "junk.mcap").write_bytes(b"not a recording at all\n" * 10)
    joints = {"stamp": {"sec": 1, "nsec": 0}, "names": ["joint1"], "positions": [0.5], "velocities": [0.0]}
    raw_mcap(
        run / "trials" / "malformed.mcap",
        [
            ("/trial/instruction", T0_NS, {"text": "put the mug in the bowl", "view": "front"}),
            ("/robot/joint_states", T0_NS + 1, joints),
            ("/robot/joint_states", T0_NS + 2, {"stamp": joints["stamp"], "names": ["joint1"]}),
            ("/trial/outcome", T0_NS + 3, {"success": False, "reason": "grasp failed"}),
        ],
        {**metadata(trial_id="malformed"), "schema_version": "1", "toolkit_version": "0.1.0"},
    )
    index = pd.read_parquet(run / "trials.parquet")
    extra = pd.DataFrame(
        [
            {"trial_id": name, "file": f"trials/{name}.mcap", "status": "interrupted"}
            for name in ("cut", "junk", "malformed")
        ]
    )
    pd.concat([index, extra], ignore_index=True).to_parquet(run / "trials.parquet")
    return run


def test_sources_follow_the_run_index(recorded_run: Path, tmp_path: Path) -> None:
    index = pd.read_parquet(recorded_run / "trials.parquet")
    sources = trial_sources(recorded_run)
    assert [s.trial_id for s in sources] == list(index["trial_id"])
    assert [s.path for s in sources] == [recorded_run / f for f in index["file"]]
    assert {s.status for s in sources} == {"finished"}
    one = sources[0].path
    assert trial_sources(one) == [TrialSource(one, one.stem)]
    bare = tmp_path / "bare"
    (bare / "trials").mkdir(parents=True)
    shutil.copy(one, bare / "trials" / one.name)
    assert trial_sources(bare) == [TrialSource(bare / "trials" / one.name, one.stem, "unindexed")]


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p / "missing", "no such trial file or run directory"),
        (lambda p: p, "not a run directory"),
        (lambda p: (p / "trials.parquet").write_text("nope") and p, "cannot read the run index"),
    ],
)
def test_sources_of_something_else_name_it(make, message: str, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    target = make(tmp_path)
    with pytest.raises(RecordingError, match=message) as info:
        trial_sources(target)
    assert str(tmp_path) in str(info.value)


def test_a_run_becomes_one_rrd_with_one_recording_per_trial(run_with_bad_files: Path, tmp_path: Path) -> None:
    out = tmp_path / "out" / "run.rrd"
    seen: list[tuple[str, str | None]] = []
    report = save_rrd(
        trial_sources(run_with_bad_files), out, on_trial=lambda s, h, e: seen.append((s.trial_id, e))
    )
    good = sorted(p for p in (run_with_bad_files / "trials").glob("e*.mcap"))
    headers = {read_header(open_trial(p)).label: p for p in good}
    assert sorted(h.label for _, h, _ in report.logged) == sorted(headers)
    failed = {s.trial_id: error for s, error in report.failed}
    assert set(failed) == {"cut", "junk", "malformed"} and not report.ok
    assert "truncated MCAP" in failed["cut"] and "not an MCAP file" in failed["junk"]
    for name, error in failed.items():
        assert str(run_with_bad_files / "trials" / f"{name}.mcap") in error, "the error names the file"
    assert "/robot/joint_states message at 1760000000000000002 ns: KeyError" in failed["malformed"]
    assert "holds what came before" in failed["malformed"]
    assert [t for t, _ in seen] == [s.trial_id for s in trial_sources(run_with_bad_files)]

    stores = read_rrd(out)
    assert sorted(s.name for s in stores) == sorted(
        [*headers, "malformed · with_naming · failed: grasp failed · INCOMPLETE"]
    )
    apps = {
        application_id(read_header(open_trial(p)))
        for p in [*good, run_with_bad_files / "trials/malformed.mcap"]
    }
    assert {s.application_id for s in stores} == apps
    assert sorted(b.application_id for b in read_rrd(out, blueprints=True)) == sorted(apps), (
        "one blueprint each"
    )
    by_name = {s.name: s for s in stores}
    for label, path in headers.items():
        view = read_header(open_trial(path)).model_view
        assert by_name[label].values(entities.depth(view), "DepthImage:meter") == [[1000.0]]
    incomplete = by_name["malformed · with_naming · failed: grasp failed · INCOMPLETE"]
    assert incomplete.values(entities.INSTRUCTION, "TextDocument:text"), "what came before the error stays"
    verified = subprocess.run(
        [str(rerun_binary()), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120
    )
    assert verified.returncode == 0, verified.stderr


def test_one_trial_is_one_recording(recorded_trial: Path, tmp_path: Path) -> None:
    out = tmp_path / "one.rrd"
    report = save_rrd(trial_sources(recorded_trial), out)
    assert report.ok and len(report.logged) == 1
    (store,) = read_rrd(out)
    assert store.name == report.logged[0][1].label


def test_play_hands_every_recording_to_its_sink(recorded_run: Path, tmp_path: Path) -> None:
    class FilePerTrial:
        def __init__(self) -> None:
            self.attached: list[str] = []
            self.detached = 0

        def attach(self, rec, header) -> None:  # type: ignore[no-untyped-def]
            self.attached.append(header.trial_id)
            rec.save(tmp_path / f"{header.trial_id}.rrd")

        def detach(self, rec) -> None:  # type: ignore[no-untyped-def]
            self.detached += 1

    sink = FilePerTrial()
    report = play(trial_sources(recorded_run), sink, point_stride=8)
    assert sink.attached == [s.trial_id for s in trial_sources(recorded_run)] and sink.detached == 2
    for trial_id in sink.attached:
        (store,) = read_rrd(tmp_path / f"{trial_id}.rrd")
        assert store.application_id.startswith("nametk manipulation: ")
    assert all(logged.observations == 1 for _, _, logged in report.logged)
