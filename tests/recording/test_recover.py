"""recover: a file cut anywhere is refused by the indexed reader and salvaged into one that opens."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tests.recording.conftest import write_trial
from toolkit.errors import RecordingError
from toolkit.recording import open_trial, salvage, schema
from toolkit.recording.recover import recover
from toolkit.recording.verify import verify_trial


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """A trial in many small chunks (16 KiB, flushed every 5 steps), so cuts fall between and inside them."""
    return write_trial(
        tmp_path_factory.mktemp("chunked") / "t.mcap", steps=40, chunk_size=16 * 1024, flush_every=5
    )


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.8, 0.97, 0.9999])
def test_a_cut_file_is_refused_then_salvaged(chunked, tmp_path: Path, fraction: float) -> None:  # type: ignore[no-untyped-def]
    data = chunked.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(RecordingError, match="truncated MCAP") as info:
        open_trial(cut)
    assert str(cut) in str(info.value)
    assert "truncated MCAP" in verify_trial(cut).problems[0]

    out = tmp_path / "recovered.mcap"
    result = recover(cut, out)
    log = open_trial(out)
    assert log.metadata["recovered"] == "true" and log.metadata["trial_id"] == "t0007"
    assert result.metadata_survived and result.attachments == ["pipeline.toml", "notes.txt"]
    assert log.attachments == chunked.attachments
    assert result.messages == log.message_count > 0
    assert result.topics == log.topic_counts()
    # Everything salvaged is what was written, in log-time order.
    original = open_trial(chunked.path)
    written = Counter((m.topic, m.log_time_ns, m.data) for m in original.messages(decode=False))
    got = list(log.messages(decode=False))
    assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)
    assert not Counter((m.topic, m.log_time_ns, m.data) for m in got) - written
    # A view whose four parts survived comes back whole (the small topics of the last second before
    # the cut are lost with it, the images may not be).
    parts = (schema.rgb_topic, schema.depth_topic, schema.calibration_topic, schema.pose_topic)
    whole = {o.view for o in chunked.observations if all(part(o.view) in result.topics for part in parts)}
    assert set(log.observations()) == whole
    for obs in chunked.observations:
        if obs.view in whole:
            assert np.array_equal(log.observations()[obs.view].rgb, obs.rgb)
    recovered = verify_trial(out)
    if fraction < 0.97:
        assert "no /trial/outcome: the trial did not finish" in recovered.problems


def test_more_of_the_file_salvages_more(chunked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = chunked.path.read_bytes()
    counts = []
    for fraction in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        counts.append(len(salvage(cut).messages))
    assert counts == sorted(counts) and counts[0] < counts[-1]


def test_a_cut_in_the_summary_keeps_every_message(chunked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunked.path.read_bytes()[:-40])
    result = recover(cut, tmp_path / "r.mcap")
    assert result.messages == open_trial(chunked.path).message_count
    assert verify_trial(tmp_path / "r.mcap").problems == []


def test_nothing_to_salvage_is_an_error(chunked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunked.path.read_bytes()[:200])
    with pytest.raises(RecordingError, match="nothing to salvage"):
        recover(cut, tmp_path / "r.mcap")
    assert not (tmp_path / "r.mcap").exists()
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(not_mcap, tmp_path / "r.mcap")


def test_recover_never_overwrites_its_source(chunked, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    src = tmp_path / "src.mcap"
    src.write_bytes(chunked.path.read_bytes()[:-100])
    before = src.read_bytes()
    with pytest.raises(RecordingError, match="not overwrite its source"):
        recover(src, src)
    with pytest.raises(RecordingError, match="not overwrite its source"):
        recover(src, tmp_path / "." / "src.mcap", overwrite=True)
    assert src.read_bytes() == before
    (tmp_path / "out.mcap").write_bytes(b"keep")
    with pytest.raises(RecordingError, match="already exists"):
        recover(src, tmp_path / "out.mcap")
    assert recover(src, tmp_path / "out.mcap", overwrite=True).messages > 0


def test_a_lost_metadata_record_is_said(tmp_path: Path) -> None:
    """A file whose trial metadata is missing still recovers, and says so."""
    from mcap.writer import Writer

    from tests.recording.conftest import T0_NS

    src = tmp_path / "nometa.mcap"
    with open(src, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel(schema.INSTRUCTION_TOPIC, "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, T0_NS, b'{"text": "x"}', T0_NS)
        w.flush()
    result = recover(src, tmp_path / "r.mcap")
    assert not result.metadata_survived
    log = open_trial(tmp_path / "r.mcap")
    assert log.metadata["recovered_note"] == "the trial metadata record was lost"
    assert any("metadata lacks" in p for p in verify_trial(tmp_path / "r.mcap").problems)
