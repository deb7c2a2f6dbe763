"""Shared test set-up.

`toolkit.sim` picks the headless GL backend (MUJOCO_GL) and must be imported
before any test module imports `mujoco`; conftest is loaded first.
"""

import toolkit.sim  # noqa: F401
