"""One imported trial, written while the bag's images stream past: `TrialStream`.

The bag is read once for its images, in its own order. Each trial keeps the
colour and depth images within `OBSERVATION_WINDOW_NS` of its observation
time; once the stream has passed that window it picks the RGB-D pair (the
colour image nearest the observation time that has a depth image within the
tolerance), opens its `TrialWriter` and writes, in time order, the
instruction, the observation, the joint states and the hand's pose, and the
colour frames kept as its film (`film_hz`). When the stream has passed the
trial's end it writes the outcome, which says that nobody has judged the
trial yet, and closes the file. Memory stays at a few images per trial.
"""

from __future__ import annotations

import functools
import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import BagError
from toolkit.perception.observation import Observation, quantised
from toolkit.recording import schema
from toolkit.recording.writer import TrialWriter
from toolkit.ros2.images import decode_color, decode_depth
from toolkit.ros2.pairing import nearest
from toolkit.ros2.plan import BagPlan
from toolkit.ros2.registration import register_depth
from toolkit.ros2.split import TrialWindow
from toolkit.sim.robot import JointState

OBSERVATION_WINDOW_NS = 500_000_000
# Images reach the recorder after their capture, by different paths: a stamp may be this far behind
# the stream's latest before a window counts as passed.
LATE_NS = 200_000_000
# Joint positions that change by more than this (rad or m) over a trial: the robot moved.
MOVED = 1e-3
NOT_JUDGED = "not judged"


@dataclass(frozen=True)
class TrialFacts:
    """What a finished imported trial reports for its index row."""

    trial_id: str
    path: Path
    pair_error_ns: int
    executed: bool
    observation_ns: int


@dataclass(order=True)
class _Event:
    time_ns: int
    order: int
    write: Callable[[TrialWriter], None] = field(compare=False)


class TrialStream:
    """The images of one `TrialWindow` as they stream past (module docstring); `offer` each image, then
    `finish`. `metadata` is the trial's `trial` record; the file goes to `path`."""

    def __init__(
        self,
        plan: BagPlan,
        window: TrialWindow,
        *,
        path: Path,
        metadata: dict[str, str],
        attachments: list[tuple[str, str, bytes]],
    ) -> None:
        self.plan, self.window, self.path = plan, window, path
        cam, trials = plan.mapping.camera, plan.mapping.trials
        self._metadata, self._attachments = metadata, attachments
        self.observation_target_ns = window.instruction.time_ns + round(trials.observation_delay_ms * 1e6)
        self._film_period_ns = round(1e9 / trials.film_hz) if trials.film_hz > 0 else 0
        self._next_film_ns = window.start_ns
        self._colors: list[tuple[int, Any]] = []
        self._depths: list[tuple[int, Any]] = []
        self._film: list[tuple[int, Any]] = []
        self._writer: TrialWriter | None = None
        self._order = itertools.count()
        self._events: list[_Event] = []
        self._last_ns = -1
        self._tolerance_ns = cam.pair_tolerance_ns
        self.facts: TrialFacts | None = None
        self._queue_small_topics()

    @property
    def done(self) -> bool:
        return self.facts is not None

    def offer(self, *, is_color: bool, stamp_ns: int, msg: Any, msgtype: str) -> None:
        """One colour or depth image of the stream (capture time `stamp_ns`)."""
        if self.done:
            return
        near = abs(stamp_ns - self.observation_target_ns) <= OBSERVATION_WINDOW_NS + self._tolerance_ns
        if self._writer is None and near:
            (self._colors if is_color else self._depths).append((stamp_ns, (msg, msgtype)))
        in_trial = self.window.start_ns <= stamp_ns < self.window.end_ns
        if is_color and self._film_period_ns and in_trial and stamp_ns >= self._next_film_ns:
            self._next_film_ns = stamp_ns + self._film_period_ns
            self._film_frame(stamp_ns, msg, msgtype)
        if self._writer is None and stamp_ns > self.observation_target_ns + OBSERVATION_WINDOW_NS + LATE_NS:
            self._open()
        if stamp_ns >= self.window.end_ns + LATE_NS:
            self.finish()

    def finish(self) -> None:
        """Write what is left and the outcome, close the file (the stream ended or passed the trial)."""
        if self.done:
            return
        if self._writer is None:
            self._open()
        writer = self._writer
        assert writer is not None
        self._flush(None)
        executed = self._moved()
        outcome = {
            "success": None,
            "reason": NOT_JUDGED,
            "executed": executed,
            "judged": False,
            "origin": self._metadata["origin"],
        }
        writer.json(schema.OUTCOME_TOPIC, outcome, max(self._last_ns, 0))
        writer.close()
        self.facts = TrialFacts(
            trial_id=self._metadata["trial_id"],
            path=self.path,
            pair_error_ns=int(self._metadata["pair_error_ns"]),
            executed=executed,
            observation_ns=int(self._metadata["observation_time_ns"]),
        )

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.abort()

    # ---- internals ---------------------------------------------------------------------------

    def _queue_small_topics(self) -> None:
        w, plan = self.window, self.plan
        payload = {
            "text": w.instruction.text,
            "trial_id": self._metadata["trial_id"],
            "instruction_id": self._metadata["instruction_id"],
            "kind": w.kind,
            "condition": self._metadata["condition"],
            "view": plan.mapping.camera.view,
            "source": plan.mapping.instruction.topic or "sidecar",
        }
        self._push(
            w.instruction.time_ns,
            lambda wr: wr.json(schema.INSTRUCTION_TOPIC, payload, w.instruction.time_ns),
        )
        for state in self._joints():
            self._push(state.time_ns, functools.partial(self._joint, state=state))

    def _joints(self) -> list[JointState]:
        return [s for s in self.plan.joints if self.window.start_ns <= s.time_ns < self.window.end_ns]

    def _joint(self, writer: TrialWriter, *, state: JointState) -> None:
        writer.joint_state(state)
        frame = self.plan.mapping.robot.end_effector_frame
        if frame:
            hand = self.plan.tf.lookup(self.plan.mapping.camera.world_frame, frame, state.time_ns)
            if hand is None:
                raise BagError(
                    f"{self.plan.path}: tf does not connect {self.plan.mapping.camera.world_frame!r} to the "
                    f"end effector {frame!r} at {state.time_ns} ns ([robot] end_effector_frame)"
                )
            quat = schema.quat_xyzw_from_rotation(hand[:3, :3])
            writer.end_effector(hand[:3, 3], quat, state.time_ns)

    def _moved(self) -> bool:
        states = self._joints()
        if len(states) < 2:
            return False
        positions = np.array([s.positions for s in states if len(s.positions) == len(states[0].positions)])
        return bool(np.ptp(positions, axis=0).max(initial=0.0) > MOVED)

    def _push(self, time_ns: int, write: Callable[[TrialWriter], None]) -> None:
        heapq.heappush(self._events, _Event(int(time_ns), next(self._order), write))

    def _film_frame(self, stamp_ns: int, msg: Any, msgtype: str) -> None:
        topic = self.plan.mapping.camera.color
        view = self.plan.mapping.camera.view

        def write(wr: TrialWriter) -> None:
            wr.execution_frame(view, decode_color(msg, msgtype, topic=topic), stamp_ns)

        if self._writer is None:
            self._push(stamp_ns, write)
            return
        if stamp_ns < self._last_ns:
            return  # arrived after later messages were written: a film frame may be left out
        self._push(stamp_ns, write)
        self._flush(stamp_ns)

    def _flush(self, until_ns: int | None) -> None:
        writer = self._writer
        assert writer is not None
        while self._events and (until_ns is None or self._events[0].time_ns <= until_ns):
            event = heapq.heappop(self._events)
            event.write(writer)
            self._last_ns = max(self._last_ns, event.time_ns)

    def _open(self) -> None:
        observation, error_ns = self._observation()
        self._metadata["pair_error_ns"] = str(error_ns)
        self._metadata["pair_error_ms"] = f"{abs(error_ns) / 1e6:.3f}"
        self._metadata["observation_time_ns"] = str(observation.time_ns)
        self._colors, self._depths = [], []
        self._writer = TrialWriter(self.path, metadata=self._metadata, attachments=self._attachments)
        self._push(observation.time_ns, lambda wr: wr.observation(observation))
        buffered = [
            e.time_ns for e in self._events if e.time_ns <= self.observation_target_ns + OBSERVATION_WINDOW_NS
        ]
        self._flush(max(buffered, default=observation.time_ns))

    def _observation(self) -> tuple[Observation, int]:
        """The RGB-D pair for the observation, and depth's offset from colour (ns)."""
        plan, cam = self.plan, self.plan.mapping.camera
        if not self._colors or not self._depths:
            which = "colour" if not self._colors else "depth"
            raise BagError(
                f"{plan.path}: trial {self._metadata['trial_id']}: no {which} image within "
                f"{OBSERVATION_WINDOW_NS / 1e6:.0f} ms of its observation time "
                f"({self.observation_target_ns} ns, the instruction {self.window.instruction.text!r})"
            )
        depth_ns = np.array([t for t, _ in self._depths], dtype=np.int64)
        order = np.argsort(depth_ns, kind="stable")
        depth_sorted = depth_ns[order]
        for color_ns, (color_msg, color_type) in sorted(
            self._colors, key=lambda c: abs(c[0] - self.observation_target_ns)
        ):
            i = nearest(depth_sorted, color_ns)
            assert i is not None
            error = int(depth_sorted[i] - color_ns)
            if abs(error) <= self._tolerance_ns:
                depth_msg, depth_type = self._depths[int(order[i])][1]
                rgb = decode_color(color_msg, color_type, topic=cam.color)
                depth = decode_depth(depth_msg, depth_type, topic=cam.depth, depth_unit_m=cam.depth_unit_m)
                return self._rgbd(rgb, depth, color_ns), error
        raise BagError(
            f"{plan.path}: trial {self._metadata['trial_id']}: no colour image near its observation time "
            f"has a depth image within {cam.pair_tolerance_ms:g} ms (raise [camera] pair_tolerance_ms)"
        )

    def _rgbd(self, rgb: np.ndarray, depth_m: np.ndarray, time_ns: int) -> Observation:
        plan = self.plan
        if plan.color_from_depth is not None and plan.depth is not None:
            depth_m = register_depth(
                depth_m, plan.depth.intrinsics, plan.color.intrinsics, plan.color_from_depth
            )
        observation = Observation(
            view=plan.mapping.camera.view,
            rgb=rgb,
            depth_m=depth_m,
            intrinsics=plan.color.intrinsics,
            world_from_camera=plan.world_from_camera(time_ns),
            time_ns=time_ns,
        )
        return quantised(observation)
