"""The matcher tests' rendered scenes serve the perception tests too."""

from tests.matcher.conftest import catalog, eval_scene  # noqa: F401  (fixtures)
