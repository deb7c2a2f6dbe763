"""The labeling configs in the checkout's `annotations/` folder and the names of their tags.

`results.py` builds and reads Label Studio results by these names; a config edited in
`annotations/` must keep them (tests/annotate/test_configs.py checks both files).
"""

from __future__ import annotations

from pathlib import Path

from toolkit.errors import AnnotationError

# The checkout's annotations/ folder (the toolkit runs from its checkout, as the demo pipeline does).
ANNOTATIONS_DIR = Path(__file__).resolve().parent.parent.parent / "annotations"
REVIEW_CONFIG = "review.xml"
COLLECTION_CONFIG = "collection.xml"
CONFIG_VERSION = 2  # of review.xml (2: the outcome of trials nobody judged); collection.xml is 1

# review.xml
IMAGE = "image"
BOXES = "boxes"
TEXT = "instruction"
ENTITIES = "entities"
CLASS = "instruction_class"
AMBIGUITY = "ambiguity"
RELATION = "refers_to"
# The outcome's choices come from the task (dynamic choices): an imported trial's task lists them, a
# simulated trial's lists none, so only trials that no physics judged ask for one.
OUTCOME = "outcome"
OUTCOME_OPTIONS = "outcomes"  # task data: [{"value": ...}] for the Choices tag
OUTCOME_PROMPT = "outcome_prompt"  # task data: the header above them ("" where none are asked)

# collection.xml: one image and one RectangleLabels per camera, the written instruction
COLLECTION_VIEWS = ("front", "back", "left", "right")
WRITTEN = "instruction"


def view_boxes(view: str) -> str:
    """The RectangleLabels tag of one view in collection.xml."""
    return f"{view}_boxes"


def load_config(name: str) -> str:
    path = ANNOTATIONS_DIR / name
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise AnnotationError(f"cannot read the labeling config {path}: {exc.strerror or exc}") from exc


def config_for(kind: str) -> str:
    """The labeling config of a project kind ("review" or "collection")."""
    return load_config(REVIEW_CONFIG if kind == "review" else COLLECTION_CONFIG)
