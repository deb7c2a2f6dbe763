"""The MuJoCo tabletop world: catalog, objects, scenes, cameras, rendering, robot."""

from toolkit.sim.gl import select_gl_backend

# Must run before anything imports mujoco (see gl.py).
select_gl_backend()
