"""What a person annotates on the paper's real-robot procedure as the test bags film it: the scenes,
the boxes drawn around their objects, and the labels of the naming and the pick-and-place trials.

The scenes are the sim's, so the boxes a careful annotator draws are their rendered visible boxes (a
pixel off, as a hand draws them); the evaluator never sees the scenes, only these labels.
"""

from __future__ import annotations

from pathlib import Path

from toolkit.annotate.schema import LabeledBox, LabeledSpan, ReviewLabel
from toolkit.sim.scene import SceneSpec

NAMING_TEXT = "The nickname of it is RainbowPup."
PLACE_TEXT = "pick up RainbowPup and place it on the box."
Box = tuple[float, float, float, float]


def paper_scenes() -> tuple[SceneSpec, SceneSpec]:
    """A cracker box alone (the naming scene), then on a table of six objects with it."""
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.scene import sample_scene

    catalog = default_catalog()
    alone = sample_scene(3, catalog, n_objects=1, scene_id="naming")
    table = sample_scene(4, catalog, n_objects=6, include=[alone.catalog_ids[0]], scene_id="table")
    return alone, table


def drawn_boxes(scene: SceneSpec, view: str = "front") -> dict[str, Box]:
    """catalog id -> the box an annotator draws around that object in `view` (640x480)."""
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild

    with SceneRenderer(rebuild(scene, default_catalog()), amodal=False) as renderer:
        frame = renderer.render_view(view)
    return {b.catalog_id: (b.box_xyxy[0] + 1, b.box_xyxy[1] + 1, b.box_xyxy[2] + 1, b.box_xyxy[3] + 1)
            for b in frame.boxes}


def _span(text: str, phrase: str, entity_type: str, box: int | None = None) -> LabeledSpan:
    start = text.index(phrase)
    return LabeledSpan(start, start + len(phrase), phrase, entity_type, box)


def naming_label(named_box: Box, outcome: str | None = "success") -> ReviewLabel:
    """"The nickname of it is RainbowPup.": `it` is the object in `named_box`."""
    return ReviewLabel(
        NAMING_TEXT,
        "front",
        (640, 480),
        "naming-object",
        "unambiguous",
        (_span(NAMING_TEXT, "it", "object_to_be_named", 0), _span(NAMING_TEXT, "RainbowPup", "name")),
        (LabeledBox("object_to_be_named", named_box),),
        outcome=outcome,
    )


def place_label(src: Box, dst: Box, candidate: Box, outcome: str | None = "success") -> ReviewLabel:
    """"pick up RainbowPup and place it on the box.": RainbowPup is in `src`, the box meant in `dst`;
    another box on the table (`candidate`) fits "the box" too, so the annotator guessed."""
    return ReviewLabel(
        PLACE_TEXT,
        "front",
        (640, 480),
        "pick-and-place",
        "multiple_candidates",
        (_span(PLACE_TEXT, "RainbowPup", "name", 0), _span(PLACE_TEXT, "the box", "dst", 1)),
        (LabeledBox("src", src), LabeledBox("dst", dst), LabeledBox("candidate", candidate)),
        outcome=outcome,
    )


def imported_paper_run(folder: Path, name: str = "robot") -> Path:
    """A bag of the procedure (the naming, then the pick-and-place) written in `folder` and imported
    as the run `folder/name`."""
    from tests.ros2.conftest import make_bag, mapping_text, write_mapping
    from toolkit.ros2.importer import import_bags
    from toolkit.ros2.mapping import load_mapping

    bag = make_bag(folder, paper_scenes())
    import_bags([bag.path], load_mapping(write_mapping(folder, mapping_text())), folder / name)
    return folder / name
