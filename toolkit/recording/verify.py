"""Is a trial recording (or a whole run) complete and consistent? `verify_trial`, `verify_run`.

A trial file passes when:

- it opens through its index (not truncated, known schema version, a
  `trial` metadata record with every required key, valid kind/condition);
- each topic's messages lie in the file in non-decreasing log time (the
  writer keeps small topics in chunks of their own, so chunks of the two
  kinds overlap in time; each topic on its own is in order);
- every `/camera/{v}/rgb` has `/camera/{v}/depth` and `/camera/{v}/calibration`,
  with the encodings of schema v1 and the calibration's width and height;
- every JSON payload decodes to an object with its topic's required keys
  (joint states: as many positions and velocities as names);
- there is exactly one `/trial/outcome`, and no message is later than it;
- `/trial/instruction`, `/ground_truth` and at least one `/imdetr/prediction`
  are there; a manipulation trial whose outcome says `executed: true` also
  has `/robot/joint_states` and an `/execution/{v}/image` topic. A trial
  imported from a ROS 2 bag (metadata `origin` = `ros2_bag`) has no
  simulator truth and no prediction (the system did not run here), names its
  bag (`bag_path`, `bag_sha256`) and holds at least one observation.

A run directory passes when every `trials/*.mcap` does and, if it has a
`trials.parquet` index, every row whose `status` is "finished" names (column
`file`, relative to the run directory) a file that exists and passes, and
every `trials/*.mcap` appears in the index. A killed trial's file fails
until it is recovered (`nametk logs recover`).
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.errors import RecordingError
from toolkit.recording import schema
from toolkit.recording.reader import TrialLog, open_trial

RUN_INDEX = "trials.parquet"
TRIALS_DIR = "trials"


@dataclass(frozen=True)
class VerifyResult:
    """One file's verdict: `ok` when `problems` is empty; `counts` are messages per topic."""

    path: Path
    ok: bool
    problems: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)


def verify_trial(path: str | Path) -> VerifyResult:
    """Check one trial file (module docstring); never raises for a bad file, it reports it."""
    p = Path(path)
    try:
        log = open_trial(p)
    except RecordingError as exc:
        return VerifyResult(p, False, [str(exc).removeprefix(f"{p}: ")])
    problems = _metadata_problems(log.metadata)
    try:
        problems += _message_problems(log)
    except RecordingError as exc:
        problems.append(str(exc).removeprefix(f"{p}: "))
    return VerifyResult(p, not problems, problems, log.topic_counts())


def verify_run(run_dir: str | Path) -> list[VerifyResult]:
    """Check every trial of a run directory, and its index when there is one (module docstring).

    The index's verdict comes first, with `trials.parquet` as its path.
    """
    root = Path(run_dir)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such run directory")
    files = sorted((root / TRIALS_DIR).glob("*.mcap"))
    results: dict[Path, VerifyResult] = {f: verify_trial(f) for f in files}
    index_path = root / RUN_INDEX
    out: list[VerifyResult] = []
    if index_path.is_file():
        problems, finished = _index_problems(root, index_path, files)
        for f in finished:
            if f not in results and f.is_file():
                results[f] = verify_trial(f)
        out.append(VerifyResult(index_path, not problems, problems))
    elif not files:
        raise RecordingError(f"{root}: no {TRIALS_DIR}/*.mcap and no {RUN_INDEX}: not a run directory")
    return out + [results[f] for f in sorted(results)]


def verify_path(path: str | Path) -> list[VerifyResult]:
    """`verify_run` for a directory, `verify_trial` for a file."""
    p = Path(path)
    if p.is_dir():
        return verify_run(p)
    if not p.exists():
        raise RecordingError(f"{p}: no such file or directory")
    return [verify_trial(p)]


def _metadata_problems(metadata: dict[str, str]) -> list[str]:
    problems = []
    missing = [k for k in schema.REQUIRED_METADATA_KEYS if not metadata.get(k)]
    if missing:
        problems.append(f"metadata lacks {', '.join(missing)}")
    if metadata.get("kind") not in schema.KINDS:
        problems.append(f"metadata kind {metadata.get('kind')!r} is not one of {', '.join(schema.KINDS)}")
    if metadata.get("condition") not in schema.CONDITIONS:
        problems.append(
            f"metadata condition {metadata.get('condition')!r} is not one of {', '.join(schema.CONDITIONS)}"
        )
    for key in schema.JSON_METADATA_KEYS:
        if key in metadata:
            try:
                json.loads(metadata[key])
            except json.JSONDecodeError:
                problems.append(f"metadata {key} is not JSON")
    return problems


class _Scan:
    """What one pass over a trial's messages (file order) collects."""

    def __init__(self) -> None:
        self.last_ns: dict[str, int] = {}
        self.disorder: dict[str, int] = defaultdict(int)
        self.sizes: dict[tuple[str, str], set[tuple[int, int]]] = defaultdict(set)
        self.encodings: dict[tuple[str, str], set[str]] = defaultdict(set)
        self.json_problems: list[str] = []
        self.outcomes: list[tuple[int, dict[str, Any]]] = []
        self.latest_other_ns = -1

    def add(self, topic: str, log_time_ns: int, data: bytes, schema_name: str, encoding: str) -> None:
        if log_time_ns < self.last_ns.get(topic, -1):
            self.disorder[topic] += 1
        self.last_ns[topic] = max(log_time_ns, self.last_ns.get(topic, -1))
        if topic != schema.OUTCOME_TOPIC:
            self.latest_other_ns = max(self.latest_other_ns, log_time_ns)
        if encoding == "json":
            self._json(topic, log_time_ns, data)
            return
        cam = schema.camera_topic_parts(topic)
        if cam is None or cam[1] not in ("rgb", "depth", "calibration") or encoding != "protobuf":
            return
        from toolkit.recording.writer import proto_class

        known = (schema.RAW_IMAGE, schema.CAMERA_CALIBRATION)
        if schema_name not in known:
            self.json_problems.append(
                f"{topic} has schema {schema_name!r}, expected one of {', '.join(known)}"
            )
            return
        msg = proto_class(schema_name)()
        msg.ParseFromString(data)
        self.sizes[cam].add((int(msg.width), int(msg.height)))
        if schema_name == schema.RAW_IMAGE:
            self.encodings[cam].add(msg.encoding)

    def _json(self, topic: str, log_time_ns: int, data: bytes) -> None:
        try:
            payload = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            self.json_problems.append(f"{topic}: a payload at {log_time_ns} ns is not JSON")
            return
        if not isinstance(payload, dict):
            self.json_problems.append(f"{topic}: a payload at {log_time_ns} ns is not an object")
            return
        missing = [k for k in schema.required_keys(topic) if k not in payload]
        if missing:
            self.json_problems.append(f"{topic}: a payload at {log_time_ns} ns lacks {', '.join(missing)}")
        if topic == schema.JOINT_STATES_TOPIC and not missing:
            lengths = {len(payload[k]) for k in ("names", "positions", "velocities")}
            if len(lengths) != 1:
                self.json_problems.append(f"{topic}: names, positions and velocities differ in length")
        if topic == schema.OUTCOME_TOPIC:
            self.outcomes.append((log_time_ns, payload))


def _message_problems(log: TrialLog) -> list[str]:
    scan = _Scan()
    schemas = {t.topic: (t.schema_name, t.message_encoding) for t in log.topics()}
    for msg in log.messages(decode=False, log_time_order=False):
        scan.add(msg.topic, msg.log_time_ns, msg.data, *schemas[msg.topic])
    problems = [f"{topic}: {n} messages earlier than the one before" for topic, n in scan.disorder.items()]
    problems += _camera_problems(log.views(), scan, set(schemas))
    problems += scan.json_problems[:10]
    if len(scan.json_problems) > 10:
        problems.append(f"... and {len(scan.json_problems) - 10} more payload problems")
    problems += _trial_problems(log.metadata, scan, set(schemas))
    return problems


def _camera_problems(views: list[str], scan: _Scan, topics: set[str]) -> list[str]:
    problems = []
    expected = {"rgb": schema.RGB_ENCODING, "depth": schema.DEPTH_ENCODING}
    for view in views:
        for topic in (schema.depth_topic(view), schema.calibration_topic(view)):
            if topic not in topics:
                problems.append(f"{schema.rgb_topic(view)} has no {topic}")
        for part, encoding in expected.items():
            seen = scan.encodings.get((view, part), set())
            if seen - {encoding}:
                problems.append(f"{view} {part} encoding {sorted(seen)}, expected {encoding!r}")
        calibrated = scan.sizes.get((view, "calibration"), set())
        for part in ("rgb", "depth"):
            sizes = scan.sizes.get((view, part), set())
            if calibrated and sizes - calibrated:
                shown = ", ".join(f"{w}x{h}" for w, h in sorted(sizes - calibrated))
                problems.append(
                    f"{view} {part} is {shown} but the calibration says "
                    + ", ".join(f"{w}x{h}" for w, h in sorted(calibrated))
                )
    return problems


def _trial_problems(metadata: dict[str, str], scan: _Scan, topics: set[str]) -> list[str]:
    problems = []
    if not scan.outcomes:
        problems.append(f"no {schema.OUTCOME_TOPIC}: the trial did not finish")
    elif len(scan.outcomes) > 1:
        problems.append(f"{len(scan.outcomes)} messages on {schema.OUTCOME_TOPIC}, expected exactly one")
    if scan.outcomes and max(t for t, _ in scan.outcomes) < scan.latest_other_ns:
        problems.append(f"{schema.OUTCOME_TOPIC} is not the last message: something was written after it")
    if metadata.get("origin") == schema.IMPORTED_ORIGIN:
        return problems + _imported_problems(metadata, topics)
    for topic in (schema.INSTRUCTION_TOPIC, schema.GROUND_TRUTH_TOPIC, schema.PREDICTION_TOPIC):
        if topic not in topics:
            problems.append(f"no {topic}")
    executed = any(bool(payload.get("executed")) for _, payload in scan.outcomes)
    if metadata.get("kind") == "manipulation" and executed:
        if schema.JOINT_STATES_TOPIC not in topics:
            problems.append(f"executed manipulation trial without {schema.JOINT_STATES_TOPIC}")
        if not any(schema.execution_view(t) for t in topics):
            problems.append("executed manipulation trial without /execution/{view}/image")
    return problems


_BAG_KEYS = ("bag_path", "bag_sha256")


def _imported_problems(metadata: dict[str, str], topics: set[str]) -> list[str]:
    problems = [f"imported trial without metadata {k}" for k in _BAG_KEYS if not metadata.get(k)]
    if schema.INSTRUCTION_TOPIC not in topics:
        problems.append(f"no {schema.INSTRUCTION_TOPIC}")
    if not any((schema.camera_topic_parts(t) or ("", ""))[1] == "rgb" for t in topics):
        problems.append("imported trial without an observation (/camera/{view}/rgb)")
    if schema.GROUND_TRUTH_TOPIC in topics:
        problems.append(f"imported trial with {schema.GROUND_TRUTH_TOPIC}: a real robot has no sim truth")
    return problems


def _index_problems(root: Path, index_path: Path, files: list[Path]) -> tuple[list[str], list[Path]]:
    """Problems of a run's index, and the files its finished rows name."""
    import pandas as pd

    try:
        table = pd.read_parquet(index_path)
    except (OSError, ValueError) as exc:
        return [f"cannot read the index: {exc}"], []
    missing_columns = [c for c in ("file", "status") if c not in table.columns]
    if missing_columns:
        return [f"the index lacks column(s) {', '.join(missing_columns)}"], []
    problems = []
    finished = []
    indexed = {(root / str(f)).resolve() for f in table["file"]}
    for rel, status in zip(table["file"], table["status"], strict=True):
        if status != "finished":
            continue
        f = root / str(rel)
        finished.append(f)
        if not f.is_file():
            problems.append(f"finished trial {rel} has no file")
    for f in files:
        if f.resolve() not in indexed:
            problems.append(f"{f.relative_to(root)} is not in the index")
    return problems, finished
