"""TrialWriter: log-time order, input checks, the metadata contract, flushing, file size."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tests.recording.conftest import JOINTS, T0_NS, metadata, observation
from toolkit.errors import RecordingError
from toolkit.recording import TrialWriter, open_trial, salvage, schema
from toolkit.sim.robot import JointState


@pytest.fixture
def writer(tmp_path: Path):  # type: ignore[no-untyped-def]
    with TrialWriter(tmp_path / "t.mcap", metadata=metadata()) as w:
        yield w


def test_a_time_before_the_last_raises(writer: TrialWriter) -> None:
    writer.json("/trial/instruction", {"text": "a"}, T0_NS + 10)
    writer.json("/trial/instruction", {"text": "b"}, T0_NS + 10)  # equal is fine
    with pytest.raises(RecordingError, match="log-time order"):
        writer.json("/memory/events", {"event": "x"}, T0_NS + 9)
    with pytest.raises(RecordingError, match="log-time order"):
        writer.observation(observation("front", np.random.default_rng(0), T0_NS))
    with pytest.raises(RecordingError, match="log-time order"):
        writer.joint_state(JointState(T0_NS, ("a",), (0.0,), (0.0,)))


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        ({"txt": "no text key"}, "lacks text"),
        ({"text": "t", "score": float("nan")}, "not JSON"),
        ({"text": "t", "time_ns": T0_NS}, "past 2\\*\\*53"),
        ({"text": "t", "thing": object()}, "not JSON"),
        (["not", "a", "dict"], "must be a dict"),
    ],
)
def test_bad_json_payloads_are_refused(writer: TrialWriter, payload: object, message: str) -> None:
    with pytest.raises(RecordingError, match=message):
        writer.json("/trial/instruction", payload, T0_NS)  # type: ignore[arg-type]


def test_big_integers_are_found_among_long_floats_and_digit_strings(tmp_path: Path) -> None:
    """The pre-filter skips floats with 17-digit mantissas and clears digit strings exactly."""
    path = tmp_path / "ints.mcap"
    fine = {"view": "front", "scores": [0.12345678901234568, 1e16, 1234567890123456.0], "id": "9" * 20}
    with TrialWriter(path, metadata=metadata()) as w:
        w.json("/matcher/scores", fine, T0_NS)
        for payload in ({**fine, "n": -(2**53) - 1}, {**fine, "deep": [{"x": [2**60]}]}):
            with pytest.raises(RecordingError, match="past 2\\*\\*53"):
                w.json("/matcher/scores", payload, T0_NS)
        w.json("/matcher/scores", {**fine, "n": 2**53}, T0_NS)  # the largest safe one is fine
    assert open_trial(path).json_messages("/matcher/scores") == [fine, {**fine, "n": 2**53}]


@pytest.mark.parametrize(
    ("positions", "message"),
    [
        ((0.0, float("nan")), "not finite"),
        ((float("inf"), 0.0), "not finite"),
        ((0.0, -np.inf), "not finite"),
        ((0.0, "x"), "not numbers"),
        ((0.0, None), "not numbers"),
    ],
)
def test_joint_states_must_be_finite_numbers(writer: TrialWriter, positions: tuple, message: str) -> None:
    with pytest.raises(RecordingError, match=message):
        writer.joint_state(JointState(T0_NS, ("a", "b"), positions, (0.0, 0.0)))


def test_joint_states_of_numpy_scalars_are_plain_numbers(tmp_path: Path) -> None:
    path = tmp_path / "js.mcap"
    positions = (np.float64(0.1), np.float32(0.5), np.int64(2))
    with TrialWriter(path, metadata=metadata()) as w:
        w.joint_state(JointState(T0_NS, ("a", "b", "c"), positions, (0.0, -1e-300, 1e300)))
    (payload,) = open_trial(path).json_messages(schema.JOINT_STATES_TOPIC)
    assert payload["positions"] == [0.1, 0.5, 2.0] and payload["velocities"] == [0.0, -1e-300, 1e300]
    assert payload["stamp"] == schema.stamp(T0_NS) and payload["names"] == ["a", "b", "c"]


def test_numpy_values_become_json(tmp_path: Path) -> None:
    path = tmp_path / "np.mcap"
    with TrialWriter(path, metadata=metadata()) as w:
        w.json("/matcher/scores", {"view": "front", "scores": np.array([0.5, 0.25]), "k": np.int64(3)}, T0_NS)
    assert open_trial(path).json_messages("/matcher/scores") == [
        {"view": "front", "scores": [0.5, 0.25], "k": 3}
    ]


def test_json_refuses_image_topics(writer: TrialWriter) -> None:
    with pytest.raises(RecordingError, match="not a JSON topic"):
        writer.json("/camera/front/rgb", {}, T0_NS)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rgb": np.zeros((48, 64, 3), np.float32)}, "rgb must be"),
        ({"depth_m": np.zeros((10, 10), np.float32)}, "does not match rgb"),
        ({"world_from_camera": np.eye(3)}, "finite 4x4"),
    ],
)
def test_bad_observations_are_refused(writer: TrialWriter, change: dict[str, object], message: str) -> None:
    obs = replace(observation("front", np.random.default_rng(0), T0_NS), **change)
    with pytest.raises(RecordingError, match=message):
        writer.observation(obs)


def test_intrinsics_must_match_the_image(writer: TrialWriter) -> None:
    obs = observation("front", np.random.default_rng(0), T0_NS)
    obs = replace(obs, intrinsics=replace(obs.intrinsics, width=65))
    with pytest.raises(RecordingError, match="intrinsics are 65x48"):
        writer.observation(obs)


def test_unquantised_depth_is_stored_in_whole_mm(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    obs = observation("front", np.random.default_rng(1), T0_NS)
    raw = replace(obs, depth_m=obs.depth_m + np.float32(0.0003))
    with TrialWriter(tmp_path / "q.mcap", metadata=metadata()) as w:
        w.observation(raw)
    assert "not quantised" in caplog.text
    back = open_trial(tmp_path / "q.mcap").observations()["front"]
    assert np.array_equal(back.depth_m, schema.quantise_depth_m(raw.depth_m))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kind": "dancing"}, "kind must be one of"),
        ({"condition": "sometimes"}, "condition must be one of"),
        ({"trial_id": ""}, "lacks trial_id"),
        ({"schema_version": "7"}, "writes schema_version 1"),
        ({"seeds": "{not json"}, "seeds is not JSON"),
        ({"seeds": 5}, "must be strings"),
    ],
)
def test_metadata_is_checked(tmp_path: Path, change: dict[str, object], message: str) -> None:
    with pytest.raises(RecordingError, match=message):
        TrialWriter(tmp_path / "m.mcap", metadata={**metadata(), **change})  # type: ignore[dict-item]
    assert not (tmp_path / "m.mcap").exists()


def test_an_existing_file_is_kept_unless_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    path.write_bytes(b"old")
    with pytest.raises(RecordingError, match="already exists"):
        TrialWriter(path, metadata=metadata())
    assert path.read_bytes() == b"old"
    TrialWriter(path, metadata=metadata(), overwrite=True).close()
    assert open_trial(path).metadata["trial_id"] == "t0007"


def test_close_twice_is_harmless_and_writes_after_close_raise(tmp_path: Path) -> None:
    w = TrialWriter(tmp_path / "t.mcap", metadata=metadata())
    w.close()
    w.close()
    with pytest.raises(RecordingError, match="closed"):
        w.json("/trial/instruction", {"text": "late"}, T0_NS)


def test_an_exception_inside_the_block_still_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    with pytest.raises(ZeroDivisionError), TrialWriter(path, metadata=metadata()) as w:
        w.json("/trial/instruction", {"text": "x"}, T0_NS)
        _ = 1 / 0
    assert open_trial(path).json_messages("/trial/instruction") == [{"text": "x"}]


_KILLED_WRITER = """
import sys, time
import numpy as np
sys.path.insert(0, {root!r})
from tests.recording.conftest import metadata
from toolkit.recording import TrialWriter
from toolkit.sim.robot import JointState

rng = np.random.default_rng(0)
w = TrialWriter({path!r}, metadata=metadata(), flush_interval_s=1.0)
start = time.time_ns()
print("start", start, flush=True)
while time.time_ns() - start < 2_500_000_000:
    now = time.time_ns()
    w.joint_state(JointState(now, ("a", "b"), (1.0, 2.0), (0.0, 0.0)))
    w.execution_frame("front", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), now)
    time.sleep(0.01)
print("writing", now, flush=True)
w.json("/memory/events", {{"event": "idle marker"}}, time.time_ns())
print("idle", flush=True)
time.sleep(600)
"""


def _salvaged_topics(path: Path) -> set[str]:
    found = salvage(path)
    return {found.channels[m.channel_id].topic for m in found.messages}


def test_a_killed_writer_leaves_all_but_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    root = str(Path(__file__).resolve().parents[2])
    child = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER.format(root=root, path=str(path))],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        lines = [child.stdout.readline().split() for _ in range(3)]
        assert [line[0] for line in lines] == ["start", "writing", "idle"], lines
        # The idle marker reaches the file through the background flush; wait for it (bounded).
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and schema.MEMORY_TOPIC not in _salvaged_topics(path):
            time.sleep(0.25)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    found = salvage(path)
    assert not found.complete and found.trial_metadata() is not None
    assert schema.MEMORY_TOPIC in _salvaged_topics(path), "the idle flush did not happen"
    topics = {m.channel_id: found.channels[m.channel_id].topic for m in found.messages}
    times = [m.log_time for m in found.messages if topics[m.channel_id] == schema.JOINT_STATES_TOPIC]
    start_ns, last_write_ns = int(lines[0][1]), int(lines[1][1])
    assert min(times) - start_ns < 1_000_000_000
    # Written up to `last_write_ns` and flushed at least once a second: at most ~1 s is missing.
    assert max(times) >= last_write_ns - 1_500_000_000
    with pytest.raises(RecordingError, match="truncated"):
        open_trial(path)


def test_a_default_trial_fits_the_8_mb_budget(tmp_path: Path) -> None:
    """4 rendered 640x480 RGB-D views, 100 JPEG frames of 320x240, 2000 joint states."""
    import cv2

    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild, sample_scene

    catalog = default_catalog()
    with SceneRenderer(rebuild(sample_scene(5, catalog, object_range=(6, 8)), catalog)) as renderer:
        frames = renderer.render_views()
    rng = np.random.default_rng(0)
    film = cv2.resize(frames[0].observation.rgb, (336, 252), interpolation=cv2.INTER_AREA)
    path = tmp_path / "default.mcap"
    t = ts = T0_NS
    with TrialWriter(path, metadata=metadata()) as w:
        for frame in frames:
            obs = frame.observation
            w.observation(replace(obs, depth_m=schema.quantise_depth_m(obs.depth_m), time_ns=t))
        for i in range(2000):
            ts = t + 1_000_000 + i * 10_000_000
            w.joint_state(JointState(ts, JOINTS, tuple(rng.normal(size=9)), tuple(rng.normal(size=9))))
            if i % 20 == 0:
                dx, dy = rng.integers(0, 16, 2)
                w.execution_frame("front", np.ascontiguousarray(film[dy : dy + 240, dx : dx + 320]), ts)
        w.json("/trial/outcome", {"success": True, "reason": "placed", "executed": True}, ts)
    size = path.stat().st_size
    assert size < 8_000_000, f"{size / 1e6:.2f} MB"
    assert open_trial(path).topic_counts()["/execution/front/image"] == 100


def test_abort_leaves_an_unfinished_file_that_recover_salvages(tmp_path: Path) -> None:
    from toolkit.recording.recover import recover

    path = tmp_path / "aborted.mcap"
    w = TrialWriter(path, metadata=metadata())
    w.json("/trial/instruction", {"text": "x"}, T0_NS)
    w.abort()
    w.abort()
    w.close()  # harmless after abort
    with pytest.raises(RecordingError, match="truncated"):
        open_trial(path)
    assert recover(path, tmp_path / "r.mcap").topics == {"/trial/instruction": 1}
