"""ROS 2 bags of real-robot trials -> a run folder of trial recordings: `import_bags`.

    RUN_DIR/run.json            the import: bags (path, sha256, storage, size), mapping, pairing, provenance
    RUN_DIR/trials.parquet      one row per trial (`TrialResult`; success None: nobody has judged it)
    RUN_DIR/trials/<id>.mcap    one recording per trial, schema v1, `origin = "ros2_bag"`, no /ground_truth
    RUN_DIR/trials/<id>.json    its row

All or nothing: every bag is checked first (`plan_bag`), then the run is
written into a hidden folder beside RUN_DIR that becomes RUN_DIR only when
every trial is written, so a failure leaves nothing behind; RUN_DIR must not
exist yet (or be empty), so nothing recorded before is ever overwritten.
Each bag is read twice: once for its small topics, once for its images.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit import __version__
from toolkit.errors import BagError
from toolkit.ros2.bag import open_bag, stamp_ns
from toolkit.ros2.mapping import Mapping
from toolkit.ros2.pairing import PairingReport
from toolkit.ros2.plan import BagPlan, plan_bag
from toolkit.ros2.trial_stream import NOT_JUDGED, TrialFacts, TrialStream
from toolkit.trials.index import RUN_FILE, result_file, trial_file, write_index, write_json_atomic
from toolkit.trials.records import TrialResult

log = logging.getLogger(__name__)

ORIGIN = "ros2_bag"
GT_SOURCE = "none"


@dataclass(frozen=True)
class BagImport:
    """One imported bag: identity, its trials, how its RGB-D pairs lined up, whether depth was registered."""

    path: Path
    sha256: str
    storage: str
    size_bytes: int
    trial_ids: tuple[str, ...]
    pairing: PairingReport
    registered: bool

    def to_dict(self) -> dict[str, object]:
        return {
            "path": str(self.path),
            "sha256": self.sha256,
            "storage": self.storage,
            "bytes": self.size_bytes,
            "trials": list(self.trial_ids),
            "pairing": self.pairing.to_dict(),
            "depth_registered": self.registered,
        }


@dataclass(frozen=True)
class ImportSummary:
    run_dir: Path
    run_id: str
    bags: tuple[BagImport, ...]
    bytes_written: int
    wall_s: float

    @property
    def trials(self) -> int:
        return sum(len(b.trial_ids) for b in self.bags)

    @property
    def bytes_read(self) -> int:
        return sum(b.size_bytes for b in self.bags)


Advance = Callable[[int], None]


def import_bags(
    bags: Sequence[Path], mapping: Mapping, out_dir: Path, *, advance: Advance | None = None
) -> ImportSummary:
    """Import `bags` into a new run folder `out_dir` (module docstring). `advance(n)` is told of every n
    images read (a progress bar). BagError / ConfigError / RecordingError name what is wrong."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise BagError(f"{out_dir} already exists and is not empty: import into a new run folder")
    if not bags:
        raise BagError("no bag to import")
    plans = [plan_bag(Path(b), mapping) for b in bags]
    run_id = time.strftime("%Y%m%d-%H%M%S") + "-" + uuid.uuid4().hex[:6]
    staging = out_dir.parent / f".{out_dir.name}.importing-{uuid.uuid4().hex[:8]}"
    try:
        staging.mkdir(parents=True)
        imports = tuple(
            _import_bag(plan, label, staging, run_id, advance or (lambda n: None))
            for plan, label in zip(plans, _labels(plans), strict=True)
        )
        _write_run_file(staging, run_id, mapping, imports)
        write_index(staging)
        written = sum(f.stat().st_size for f in staging.rglob("*") if f.is_file())
        if out_dir.exists():
            out_dir.rmdir()
        os.replace(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return ImportSummary(out_dir, run_id, imports, written, time.perf_counter() - t0)


def _labels(plans: list[BagPlan]) -> list[str]:
    """A short, unique, file-name-safe label per bag (its name), for trial ids."""
    out: list[str] = []
    for plan in plans:
        base = re.sub(r"[^a-z0-9_-]+", "-", plan.path.name.removesuffix(plan.path.suffix).lower()).strip("-")
        label, n = base or "bag", 2
        while label in out:
            label, n = f"{base}-{n}", n + 1
        out.append(label)
    return out


def _import_bag(plan: BagPlan, label: str, run_dir: Path, run_id: str, advance: Advance) -> BagImport:
    cam = plan.mapping.camera
    streams = [
        TrialStream(
            plan,
            window,
            path=trial_file(run_dir, _trial_id(label, window.index)),
            metadata=_metadata(
                plan, window.index, window.kind, window.episode, label, run_id, window.instruction.text
            ),
            attachments=[("mapping.toml", "application/toml", plan.mapping.text.encode("utf-8"))],
        )
        for window in plan.trials
    ]
    color_ns: list[int] = []
    depth_ns: list[int] = []
    types = {cam.color: plan.topics[cam.color].msgtype, cam.depth: plan.topics[cam.depth].msgtype}
    try:
        with open_bag(plan.path, ros_distro=plan.mapping.bag.ros_distro) as bag:
            for n, m in enumerate(bag.messages([cam.color, cam.depth]), start=1):
                stamp = stamp_ns(m.msg.header) or m.log_time_ns  # an unstamped image: when it was received
                is_color = m.topic == cam.color
                (color_ns if is_color else depth_ns).append(stamp)
                for stream in streams:
                    stream.offer(is_color=is_color, stamp_ns=stamp, msg=m.msg, msgtype=types[m.topic])
                if n % 16 == 0:
                    advance(16)
            for stream in streams:
                stream.finish()
    except BaseException:
        for stream in streams:
            stream.abort()
        raise
    facts = [s.facts for s in streams if s.facts is not None]
    for window, fact in zip(plan.trials, facts, strict=True):
        _write_row(run_dir, run_id, plan, window.kind, window.episode, label, window.instruction.text, fact)
    in_trials = np.array(
        [t for t in color_ns if any(w.start_ns <= t < w.end_ns for w in plan.trials)], dtype=np.int64
    )
    pairing = PairingReport.of(
        in_trials,
        np.array(depth_ns, dtype=np.int64),
        tolerance_ns=cam.pair_tolerance_ns,
        observation_ns=[f.pair_error_ns for f in facts],
    )
    log.info("%s: %d trials; %s", plan.path, len(facts), pairing.line())
    return BagImport(
        path=plan.path.resolve(),
        sha256=plan.sha256,
        storage=plan.storage,
        size_bytes=plan.size_bytes,
        trial_ids=tuple(f.trial_id for f in facts),
        pairing=pairing,
        registered=plan.color_from_depth is not None,
    )


def _trial_id(label: str, index: int) -> str:
    return f"{label}-t{index:03d}"


def _episode_id(label: str, episode: int) -> str:
    return f"{label}-e{episode:02d}"


def _metadata(
    plan: BagPlan, index: int, kind: str, episode: int, label: str, run_id: str, text: str
) -> dict[str, str]:
    from toolkit.trials.run import git_commit

    mapping, trial_id = plan.mapping, _trial_id(label, index)
    topics = {
        "color": mapping.camera.color,
        "depth": mapping.camera.depth,
        "color_info": mapping.camera.color_info,
        "depth_info": mapping.camera.depth_info,
        "joints": mapping.robot.joints,
        "instruction": mapping.instruction.topic or str(mapping.sidecar_path()),
    }
    return {
        "trial_id": trial_id,
        "run_id": run_id,
        "kind": kind,
        "condition": mapping.trials.condition,
        "instruction_id": trial_id,
        "toolkit_version": __version__,
        "git_commit": git_commit(),
        "origin": ORIGIN,
        "gt_source": GT_SOURCE,
        "scene_id": trial_id,
        "table_scene_id": _episode_id(label, episode),
        "pair_id": "",
        "shows_index": "",
        "view": mapping.camera.view,
        "text": text,
        "bag_path": str(plan.path.resolve()),
        "bag_sha256": plan.sha256,
        "bag_storage": plan.storage,
        "bag_topics": json.dumps(topics, sort_keys=True),
        "ros_distro": mapping.bag.ros_distro,
        "mapping_source": mapping.source,
        "procedure": mapping.trials.procedure,
        "depth_registered": "true" if plan.color_from_depth is not None else "false",
        "pair_tolerance_ms": f"{mapping.camera.pair_tolerance_ms:g}",
    }


def _write_row(
    run_dir: Path,
    run_id: str,
    plan: BagPlan,
    kind: str,
    episode: int,
    label: str,
    text: str,
    fact: TrialFacts,
) -> None:
    row = TrialResult(
        trial_id=fact.trial_id,
        run_id=run_id,
        kind=kind,
        condition=plan.mapping.trials.condition,
        instruction_id=fact.trial_id,
        pair_id="",
        scene_id=fact.trial_id,
        table_scene_id=_episode_id(label, episode),
        view=plan.mapping.camera.view,
        text=text,
        instruction_class="",
        predicted_class="",
        ambiguity="",
        success=None,
        reason=NOT_JUDGED,
        executed=fact.executed,
        physical_success=None,
        naming_ok=None,
        class_ok=None,
        phrases_ok=None,
        boxes_ok=None,
        file=str(fact.path.relative_to(run_dir)),
        bytes=fact.path.stat().st_size,
        status="finished",
        wall_s=0.0,
    )
    write_json_atomic(result_file(run_dir, fact.trial_id), row.to_dict())


def _write_run_file(run_dir: Path, run_id: str, mapping: Mapping, imports: tuple[BagImport, ...]) -> None:
    from toolkit.trials.run import git_commit

    write_json_atomic(
        run_dir / RUN_FILE,
        {
            "run_id": run_id,
            "origin": ORIGIN,
            "mapping": {"source": mapping.source, "procedure": mapping.trials.procedure},
            "mapping_text": mapping.text,
            "bags": [b.to_dict() for b in imports],
            "provenance": {"toolkit_version": __version__, "git_commit": git_commit()},
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
