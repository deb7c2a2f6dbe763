"""naming-toolkit: naming objects for vision-and-language manipulation.

`import toolkit` stays light: torch, mujoco and friends load inside the
subpackages that use them.
"""

from toolkit.errors import NametkError

__version__ = "0.1.0"
__all__ = ["NametkError", "__version__"]
