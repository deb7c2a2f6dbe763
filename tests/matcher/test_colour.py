"""Table-relative colour signatures: a lamp cancels out, a nearby colour does not."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import MatcherError
from toolkit.matcher.colour import colour_distance, scene_signatures, table_colour, view_signatures
from toolkit.matcher.matching import COLOUR_WEIGHTS, FewShotMatcher, MatchConfig
from toolkit.matcher.memory import ObjectMemory
from toolkit.perception.crops import ObjectCrop
from toolkit.sim.catalog import Catalog

TABLE_RGB = (176, 150, 118)  # a wooden table
SIZE = 48


def object_crop(rgb: tuple[int, int, int], *, table: tuple[int, int, int] = TABLE_RGB,
                lamp: tuple[float, float, float] = (1.0, 1.0, 1.0), table_seen: bool = True) -> ObjectCrop:
    """A 48 px crop: a disc of `rgb` at 0.50 m on a table at 0.56 m (or filling the crop), lit by `lamp`."""
    yy, xx = np.mgrid[:SIZE, :SIZE]
    radius = SIZE if not table_seen else SIZE // 4
    mask = (yy - SIZE / 2) ** 2 + (xx - SIZE / 2) ** 2 < radius**2
    image = np.where(mask[..., None], np.array(rgb, np.float32), np.array(table, np.float32))
    lit = np.clip(image * np.array(lamp, np.float32), 0, 255).astype(np.uint8)
    depth = np.where(mask, 0.50, 0.56).astype(np.float32)
    return ObjectCrop(rgb=lit, depth_m=depth, mask=mask, box_xyxy=(0.0, 0.0, SIZE, SIZE), size_m=(0.05, 0.05))


RED_MUG, ORANGE_MUG = (160, 52, 44), (170, 84, 40)  # one shape, bodies a nearby hue apart
WARM_BULB = (1.15, 1.0, 0.72)


def test_a_lamp_moves_the_signature_far_less_than_a_nearby_colour() -> None:
    memorised = view_signatures([object_crop(RED_MUG)])
    under_lamp = scene_signatures([object_crop(c, lamp=WARM_BULB) for c in (RED_MUG, ORANGE_MUG)])
    target, twin = colour_distance(under_lamp, memorised)
    assert target < 0.02  # what uint8 rounding leaves
    assert twin > 10 * target and twin > 0.2
    raw_shift = np.log(WARM_BULB[0]) - np.log(WARM_BULB[2])  # what the lamp does to log R/G - log B/G
    assert raw_shift > 0.4 and target < raw_shift / 20


def test_a_crop_with_no_table_in_sight_uses_the_scenes_reading() -> None:
    hidden = object_crop(RED_MUG, lamp=WARM_BULB, table_seen=False)
    assert table_colour(hidden) is None
    scene = scene_signatures([hidden, object_crop(ORANGE_MUG, lamp=WARM_BULB)])
    assert colour_distance(scene[:1], view_signatures([object_crop(RED_MUG)]))[0] < 0.02
    assert np.isfinite(view_signatures([hidden])).all()  # no table at all: a fixed white reference


def test_the_colour_scorers_need_the_candidates_colours() -> None:
    with ObjectMemory(":memory:") as memory:
        memory.add_view("Mug", object_crop(RED_MUG), embedding=np.ones(4, np.float32) / 2, model_id="m")
        matcher = FewShotMatcher(_FixedEmbedder(), memory, config=MatchConfig(scorer="cosine+colour"))
        candidates = np.ones((2, 4), np.float32) / 2  # the embedding cannot tell them apart
        with pytest.raises(MatcherError, match="colour signature"):
            matcher.match_embeddings("Mug", candidates, [(0, 0, 1, 1)] * 2)
        colours = scene_signatures([object_crop(c, lamp=WARM_BULB) for c in (ORANGE_MUG, RED_MUG)])
        result = matcher.match_embeddings("Mug", candidates, [(0, 0, 1, 1), (2, 2, 3, 3)], colours=colours)
    assert result.index == 1 and result.margin > 0
    assert MatchConfig(scorer="svm").colour == 0
    assert MatchConfig(scorer="svm+colour").colour == COLOUR_WEIGHTS["svm"]
    with pytest.raises(MatcherError, match="colour_weight"):
        MatchConfig(scorer="svm+colour", colour_weight=-1.0)


def test_a_new_view_of_the_name_changes_its_colour_at_once() -> None:
    # The matcher keeps each set of views' signatures; a view that replaces another must not be
    # answered with the signatures of the set it replaced.
    candidates = np.ones((2, 4), np.float32) / 2
    colours = scene_signatures([object_crop(c) for c in (ORANGE_MUG, RED_MUG)])
    with ObjectMemory(":memory:", max_views=1) as memory:
        matcher = FewShotMatcher(_FixedEmbedder(), memory, config=MatchConfig(scorer="cosine+colour"))
        answers = []
        for memorised in (RED_MUG, ORANGE_MUG, RED_MUG):
            memory.add_view("Mug", object_crop(memorised), embedding=candidates[0], model_id="m")
            result = matcher.match_embeddings("Mug", candidates, [(0, 0, 1, 1)] * 2, colours=colours)
            answers.append(result.index)
    assert answers == [1, 0, 1]


def test_under_a_lamp_the_colour_term_finds_the_target_its_twin_hid(catalog: Catalog) -> None:
    # Hard episode 79 (the benchmark's seeds): a marker pen memorised under the usual light, queried
    # under a home lamp beside a pen of its shape with a body of a nearby colour. The shipped
    # embedding takes the twin with either scorer; its colour relative to the table does not.
    from toolkit.matcher.checkpoint import load_embedder
    from toolkit.matcher.evaluation import build_hard_episode

    episode = build_hard_episode(79, catalog)
    assert episode is not None and episode.case == "same_shape+lighting"
    embedder = load_embedder()
    frame, proposals = episode.query.frame, list(episode.query.proposals)
    right = {}
    with ObjectMemory(":memory:") as memory:
        for crop in episode.memory_crops:
            memory.add_view("Pen", crop, embedding=embedder.embed([crop])[0], model_id=embedder.model_id)
        for scorer in ("svm", "cosine", "svm+colour", "cosine+colour"):
            matcher = FewShotMatcher(embedder, memory, config=MatchConfig(scorer=scorer))
            result = matcher.find("Pen", frame.rgb, frame.depth_m, proposals, intrinsics=frame.intrinsics)
            right[scorer] = episode.query.correct(result.index)
    assert right == {"svm": False, "cosine": False, "svm+colour": True, "cosine+colour": True}


class _FixedEmbedder:
    """Only its model_id is read: these tests give every embedding."""

    model_id = "m"

    def embed(self, crops: list[ObjectCrop]) -> np.ndarray:
        raise AssertionError("the test passes embeddings; nothing should be embedded")
