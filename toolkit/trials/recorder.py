"""One trial's recording: the trial code's side of `toolkit.recording.TrialWriter`.

Every message is stamped by the trial's clock (`clock.TrialClock`). With
recording off (`[recording] enabled = false`, the overhead benchmark's
baseline) nothing is rendered or written, and the trial is otherwise the same.

Filmed execution: one camera (the trial's own view) at `execution_hz` of
simulated time and `execution_width` x `execution_height`, JPEG, rendered
without shadows (about 3x faster at 320x240, and the frames are for people,
not models); joint states and the end-effector pose at the controller's hook
rate.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

import mujoco
import numpy as np

from toolkit.perception.observation import Observation
from toolkit.sim.panda import END_EFFECTOR_SITE
from toolkit.sim.render import SceneRenderer
from toolkit.sim.robot import JointState, StepHook
from toolkit.sim.world import ROBOT_PREFIX, World
from toolkit.trials.clock import TrialClock
from toolkit.trials.pipeline import Recording


class TrialRecorder:
    """Writes one trial's MCAP (or nothing, when `path` is None); a context manager."""

    def __init__(
        self,
        path: Path | None,
        *,
        metadata: dict[str, str],
        attachments: list[tuple[str, str, bytes]],
        settings: Recording,
        clock: TrialClock,
    ) -> None:
        self.settings, self.clock = settings, clock
        self._writer: Any = None
        if path is not None:
            from toolkit.recording.writer import TrialWriter

            self._writer = TrialWriter(
                path, metadata=metadata, attachments=attachments, jpeg_quality=settings.jpeg_quality
            )

    def __enter__(self) -> TrialRecorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        elif self._writer is not None:
            # What was written stays, unfinished on purpose: the trial is listed as interrupted.
            self._writer.abort()
            self._writer = None

    @property
    def enabled(self) -> bool:
        return self._writer is not None

    def observation(self, obs: Observation) -> None:
        if self._writer is not None:
            self._writer.observation(obs)

    def json(self, topic: str, payload: dict[str, Any]) -> None:
        if self._writer is not None:
            self._writer.json(topic, payload, self.clock.now())

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def execution_hook(self, world: World, view: str) -> tuple[StepHook | None, SceneRenderer | None]:
        """The StepHook that films `view` and logs the robot during execution, and the renderer it owns
        (close it after the episode); (None, None) with recording off."""
        if self._writer is None:
            return None, None
        writer, clock, settings = self._writer, self.clock, self.settings
        renderer = SceneRenderer(
            world, width=settings.execution_width, height=settings.execution_height, amodal=False
        )
        site = world.model.site(ROBOT_PREFIX + END_EFFECTOR_SITE).id
        period_ns = round(1e9 / settings.execution_hz)
        next_frame = [0]
        clock.start_execution(round(world.data.time * 1e9))

        def hook(state: JointState) -> None:
            t = clock.at_sim(state.time_ns)
            writer.joint_state(JointState(t, state.names, state.positions, state.velocities))
            quat_wxyz = np.empty(4)
            mujoco.mju_mat2Quat(quat_wxyz, world.data.site_xmat[site])
            writer.end_effector(world.data.site_xpos[site].copy(), quat_wxyz[[1, 2, 3, 0]], t)
            if state.time_ns >= next_frame[0]:
                # On a fixed grid of sim time, not `now + period`: hooks come every 40 ms, so that
                # would round every period up to the hook grid and film 2 Hz at 1.92.
                next_frame[0] += period_ns * (1 + (state.time_ns - next_frame[0]) // period_ns)
                writer.execution_frame(view, renderer.render_rgb(view, shadows=False), t)

        return hook, renderer
