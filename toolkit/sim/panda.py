"""The Franka Panda from the `gymnasium-robotics` package, loaded as an MjSpec.

The package's MJCF includes its meshes by relative paths, so it is parsed
through a small wrapper file placed next to a link to its asset folder, and
the mesh paths are then made absolute so the spec can be attached anywhere.
"""

from __future__ import annotations

import importlib.util
import tempfile
from pathlib import Path

import mujoco

from toolkit.errors import SceneError

PANDA_BASE_BODY = "panda_base"
JOINT_NAMES = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
END_EFFECTOR_SITE = "end_effector"

_WRAPPER = """<mujoco model="panda">
  <include file="franka_assets/assets.xml"/>
  <include file="franka_assets/actuator.xml"/>
  <worldbody>
    <body name="{base}"><include file="franka_assets/chain.xml"/></body>
  </worldbody>
</mujoco>"""


def franka_assets_dir() -> Path:
    """Where gymnasium-robotics keeps its Franka assets (found without importing it:
    its import prints a deprecation banner and pulls in gymnasium)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise SceneError("the Panda needs the 'gymnasium-robotics' package: pip install it")
    root = Path(next(iter(spec.submodule_search_locations)))
    path = root / "envs" / "assets" / "kitchen_franka" / "franka_assets"
    if not (path / "chain.xml").exists():
        raise SceneError(f"gymnasium-robotics has no Franka assets at {path}")
    return path


def load_panda_spec() -> mujoco.MjSpec:
    """A fresh MjSpec of the Panda arm with its gripper; the root body is `panda_base`."""
    assets = franka_assets_dir()
    with tempfile.TemporaryDirectory(prefix="nametk-panda-") as tmp:
        (Path(tmp) / "franka_assets").symlink_to(assets)
        wrapper = Path(tmp) / "panda.xml"
        wrapper.write_text(_WRAPPER.format(base=PANDA_BASE_BODY), encoding="utf-8")
        spec = mujoco.MjSpec.from_file(str(wrapper))
    for mesh in spec.meshes:
        mesh.file = str(assets / "meshes" / mesh.file)
    return spec
