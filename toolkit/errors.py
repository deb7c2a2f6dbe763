"""The toolkit's one error hierarchy.

Library code raises these; only the CLI turns them into messages and exit
codes. Each class builds its own message from the facts it is given.
"""

from __future__ import annotations


class NametkError(Exception):
    """Base of every error the toolkit raises on purpose."""


class CatalogError(NametkError):
    """The object catalog is malformed or an object id is unknown."""


class UnknownObjectError(CatalogError):
    def __init__(self, object_id: str, known: list[str]) -> None:
        hint = ", ".join(sorted(known)[:8])
        super().__init__(f"unknown object id {object_id!r} (known ids include: {hint}, ...)")
        self.object_id = object_id


class SceneError(NametkError):
    """A scene cannot be sampled, placed, settled or rebuilt."""


class RenderError(NametkError):
    """Headless rendering is unavailable or failed."""


class RobotError(NametkError):
    """A robot skill could not be planned or executed (IK failure, empty box...)."""


class LanguageError(NametkError):
    """Instruction generation failed (unknown template placeholder, empty scene...)."""


class DatasetError(NametkError):
    """A dataset directory is missing, corrupt or inconsistent."""


class ModelError(NametkError):
    """Bad model input, or a checkpoint that cannot be loaded."""


class PerceptionError(NametkError):
    """Bad perception input: images that disagree, no table plane, an empty crop."""


class MatcherError(PerceptionError):
    """Bad matcher input (unknown name, bad candidates) or a broken memory store."""


class ConfigError(NametkError):
    """A configuration or pipeline file is invalid."""


class RecordingError(NametkError):
    """A trial recording cannot be written, read, verified or recovered."""


class TrialError(NametkError):
    """A trial or a run cannot be set up (bad pipeline, missing checkpoint, unknown eval set)."""


class BagError(NametkError):
    """A ROS 2 bag cannot be read, or cannot be imported as its mapping file says (a missing topic, no
    camera info, an unknown image encoding, depth that cannot be registered to the colour camera)."""


class AnnotationError(NametkError):
    """Label Studio cannot be started or reached, refuses the credentials, or sends an annotation or
    export that cannot be read; or a local annotation folder is inconsistent."""
