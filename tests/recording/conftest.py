"""A small, seeded, complete trial written with TrialWriter, and what was written into it."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from toolkit.perception.observation import Observation
from toolkit.recording import TrialWriter, quantise_depth_m
from toolkit.sim.cameras import Intrinsics
from toolkit.sim.robot import JointState

T0_NS = 1_760_000_000_123_456_789
VIEWS = ("front", "back", "left", "right")
JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "joint7", "finger_left", "finger_right")


def metadata(**extra: str) -> dict[str, str]:
    return {
        "trial_id": "t0007",
        "run_id": "run-test",
        "kind": "manipulation",
        "condition": "with_naming",
        "instruction_id": "eval-0042",
        "git_commit": "0123abcd",
        "scene_spec": '{"scene_id": "seed5", "objects": []}',
        "seeds": '{"scene": 5}',
        **extra,
    }


def camera_pose(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    pose = np.eye(4)
    pose[:3, :3] = q * np.sign(np.linalg.det(q))
    pose[:3, 3] = rng.uniform(-1, 1, 3)
    return pose


def observation(
    view: str, rng: np.random.Generator, time_ns: int, *, width: int = 64, height: int = 48
) -> Observation:
    depth = rng.uniform(0.3, 1.6, (height, width)).astype(np.float32)
    depth[rng.random((height, width)) < 0.1] = 0.0
    return Observation(
        view=view,
        rgb=rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        depth_m=quantise_depth_m(depth),
        intrinsics=Intrinsics(
            width=width, height=height, fx=55.5, fy=56.25, cx=width / 2 + 0.25, cy=height / 2
        ),
        world_from_camera=camera_pose(rng),
        time_ns=time_ns,
    )


def smooth_frame(rng: np.random.Generator, height: int = 48, width: int = 64) -> np.ndarray:
    """A smooth image (JPEG keeps it within a few levels)."""
    y, x = np.mgrid[0:height, 0:width]
    base = rng.uniform(40, 200, 3)
    img = base + 30 * np.sin(x[..., None] / 9.0 + np.arange(3)) + 20 * np.cos(y[..., None] / 7.0)
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass
class Written:
    """What `write_trial` put in the file, per topic, in write order."""

    path: Path
    observations: list[Observation] = field(default_factory=list)
    json: dict[str, list[tuple[int, dict[str, Any]]]] = field(default_factory=dict)
    frames: list[tuple[str, int, np.ndarray]] = field(default_factory=list)
    end_effector: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)
    joint_states: list[JointState] = field(default_factory=list)
    attachments: dict[str, bytes] = field(default_factory=dict)


def write_trial(
    path: Path,
    *,
    seed: int = 0,
    views: tuple[str, ...] = VIEWS,
    steps: int = 30,
    outcome: bool = True,
    chunk_size: int = 1024 * 1024,
    flush_every: int = 0,
    **writer_options: Any,
) -> Written:
    """A complete manipulation trial: observations, instruction, predictions, execution, outcome."""
    rng = np.random.default_rng(seed)
    out = Written(path, attachments={"pipeline.toml": b'[trial]\nname = "test"\n', "notes.txt": b"seeded"})
    attachments = [
        ("pipeline.toml", "application/toml", out.attachments["pipeline.toml"]),
        ("notes.txt", "text/plain", out.attachments["notes.txt"]),
    ]
    t = ts = T0_NS

    def add_json(w: TrialWriter, topic: str, payload: dict[str, Any], time_ns: int) -> None:
        w.json(topic, payload, time_ns)
        out.json.setdefault(topic, []).append((time_ns, payload))

    with TrialWriter(
        path, metadata=metadata(), attachments=attachments, chunk_size=chunk_size, **writer_options
    ) as w:
        add_json(w, "/ground_truth", {"scene_id": "seed5", "src": "mug_blue", "dst": "bowl_red"}, t)
        for view in views:
            obs = observation(view, rng, t)
            w.observation(obs)
            out.observations.append(obs)
        add_json(
            w, "/trial/instruction", {"text": "put the teacup on the blue mug", "id": "eval-0042"}, t + 1
        )
        for i, view in enumerate(views):
            add_json(
                w,
                "/imdetr/prediction",
                {
                    "view": view,
                    "instruction_class": "pick-and-place",
                    "phrases": [
                        {"text": "the teacup", "start": 4, "end": 14, "box_xyxy": [1.5, 2.25, 30.0, 40.0]}
                    ],
                    "class_probs": {"pick-and-place": 0.9, "naming-object": 0.1},
                },
                t + 10 + i,
            )
        add_json(w, "/matcher/scores", {"view": "front", "scores": [0.25, 0.75]}, t + 20)
        add_json(w, "/memory/events", {"event": "lookup", "name": "teacup", "found": True}, t + 21)
        for step in range(steps):
            ts = t + 1_000_000 + step * 10_000_000
            js = JointState(
                ts,
                JOINTS,
                tuple(float(v) for v in rng.normal(size=9)),
                tuple(float(v) for v in rng.normal(size=9)),
            )
            w.joint_state(js)
            out.joint_states.append(js)
            position, quat = rng.normal(size=3), rng.normal(size=4)
            quat /= np.linalg.norm(quat)
            w.end_effector(position, quat, ts)
            out.end_effector.append((ts, position, quat))
            if step % 5 == 0:
                frame = smooth_frame(rng)
                w.execution_frame("front", frame, ts)
                out.frames.append(("front", ts, frame))
            if flush_every and step % flush_every == flush_every - 1:
                w.flush()
        if outcome:
            add_json(w, "/trial/outcome", {"success": True, "reason": "placed", "executed": True}, ts + 1)
    return out


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> Written:
    return write_trial(tmp_path_factory.mktemp("trial") / "t0007.mcap")


def isolated_env(home: Path) -> dict[str, str]:
    """Environment for a subprocess that keeps Rerun's config and analytics inside `home`."""
    env = dict(os.environ)
    env.update(
        HOME=str(home),
        XDG_CONFIG_HOME=str(home / "config"),
        XDG_DATA_HOME=str(home / "data"),
        XDG_CACHE_HOME=str(home / "cache"),
        XDG_STATE_HOME=str(home / "state"),
    )
    return env


def raw_mcap(
    path: Path, messages: list[tuple[str, int, dict[str, Any]]], trial_metadata: dict[str, str]
) -> Path:
    """A finished MCAP written with the bare mcap writer: JSON `messages` (topic, log time, payload) in
    the order given (so out of order if asked) and a `trial` metadata record."""
    import json

    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        writer.add_metadata("trial", trial_metadata)
        channels: dict[str, int] = {}
        for topic, time_ns, payload in messages:
            if topic not in channels:
                schema_id = writer.register_schema(
                    name=topic, encoding="jsonschema", data=b'{"type":"object"}'
                )
                channels[topic] = writer.register_channel(
                    topic=topic, message_encoding="json", schema_id=schema_id
                )
            writer.add_message(channels[topic], time_ns, json.dumps(payload).encode(), time_ns)
        writer.finish()
    return path
