"""The few-shot matcher on rendered scenes, with the shipped checkpoint and the EfficientNet baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.matcher.conftest import render
from toolkit.boxes import iou_xyxy
from toolkit.errors import MatcherError, PerceptionError
from toolkit.matcher.checkpoint import CONFIG_FILE, WEIGHTS_FILE, load_matcher, shipped_checkpoint_dir
from toolkit.matcher.matching import FewShotMatcher, MatchConfig
from toolkit.matcher.memory import ObjectMemory
from toolkit.perception.proposals import Proposal, propose
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ViewFrame

TARGET = "rubber_duck"
OTHER = "blue_mug"


def proposals_of(frame: ViewFrame) -> list[Proposal]:
    return propose(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera)


def memorise_lone(matcher: FewShotMatcher, catalog: Catalog, name: str, object_id: str, seed: int) -> None:
    """The naming procedure: the object alone on the table, memorised from its four views."""
    for frame in render(catalog, seed, n_objects=1, include=[object_id]):
        (proposal,) = proposals_of(frame)
        matcher.memorise(name, frame.rgb, frame.depth_m, proposal.box_xyxy, intrinsics=frame.intrinsics,
                         mask=proposal.mask, metadata={"view": frame.view})


@pytest.fixture(scope="module")
def scene_with_both(catalog: Catalog) -> ViewFrame:
    frames = render(catalog, 515, object_range=(6, 7), include=[TARGET, OTHER], views=("front",), amodal=True)
    return frames[0]


@pytest.fixture(scope="module")
def scene_without(catalog: Catalog) -> ViewFrame:
    ids = [i for i in catalog.ids if catalog[i].category not in ("duck",)]
    include = ["cola_can", "wine_bottle", "apple", "sugar_box", "tennis_ball", "white_bowl"]
    assert all(i in ids for i in include)
    return render(catalog, 616, n_objects=6, include=include, views=("front",))[0]


@pytest.fixture(scope="module")
def matcher(catalog: Catalog) -> FewShotMatcher:
    found = load_matcher()
    memorise_lone(found, catalog, "Quacky", TARGET, seed=11)
    return found


def test_the_shipped_checkpoint_is_small_and_pickle_free() -> None:
    folder = shipped_checkpoint_dir()
    files = {p.name for p in folder.iterdir()}
    assert {WEIGHTS_FILE, CONFIG_FILE} <= files
    assert not [f for f in files if f.endswith((".pt", ".pth", ".pkl", ".bin"))]
    assert (folder / WEIGHTS_FILE).stat().st_size < 5_000_000


def test_an_obvious_match_is_found(matcher: FewShotMatcher, scene_with_both: ViewFrame) -> None:
    frame = scene_with_both
    result = matcher.find("quacky", frame.rgb, frame.depth_m, proposals_of(frame),
                          intrinsics=frame.intrinsics)
    truth = next(b for b in frame.boxes if b.catalog_id == TARGET)
    assert result.found and result.box_xyxy is not None
    assert iou_xyxy(result.box_xyxy, truth.box_xyxy) >= 0.5
    assert result.margin > 0 and result.score == max(result.scores)


def test_an_absent_object_is_not_found(matcher: FewShotMatcher, scene_without: ViewFrame) -> None:
    frame = scene_without
    result = matcher.find("Quacky", frame.rgb, frame.depth_m, proposals_of(frame),
                          intrinsics=frame.intrinsics)
    assert not result.found and result.box_xyxy is None
    assert len(result.scores) >= 5


def test_several_named_objects_are_told_apart(catalog: Catalog, scene_with_both: ViewFrame) -> None:
    frame = scene_with_both
    proposals = proposals_of(frame)
    with ObjectMemory(":memory:") as memory:
        m = load_matcher(memory=memory)
        memorise_lone(m, catalog, "Quacky", TARGET, seed=11)
        memorise_lone(m, catalog, "Mr Mug", OTHER, seed=12)
        m.memory.rename("Mr Mug", "Muggy")
        for name, object_id in (("Quacky", TARGET), ("muggy", OTHER)):
            result = m.find(name, frame.rgb, frame.depth_m, proposals, intrinsics=frame.intrinsics)
            truth = next(b for b in frame.boxes if b.catalog_id == object_id)
            assert result.found and iou_xyxy(proposals[result.index or 0].box_xyxy, truth.box_xyxy) >= 0.5


def test_unknown_names_and_empty_crops_are_errors(matcher: FewShotMatcher,
                                                  scene_with_both: ViewFrame) -> None:
    frame = scene_with_both
    with pytest.raises(MatcherError, match="no object named 'Nobody'"):
        matcher.find("Nobody", frame.rgb, frame.depth_m, proposals_of(frame), intrinsics=frame.intrinsics)
    with pytest.raises(PerceptionError, match="empty crop"):
        matcher.memorise("Quacky", frame.rgb, frame.depth_m, (100, 100, 100, 180),
                         intrinsics=frame.intrinsics)
    with pytest.raises(PerceptionError, match="empty crop"):
        matcher.memorise("Quacky", frame.rgb, frame.depth_m, (700, 10, 760, 60), intrinsics=frame.intrinsics)
    with pytest.raises(PerceptionError, match="empty crop"):
        # A box on the background above the table: no depth reading, nothing to remember.
        matcher.memorise("Quacky", frame.rgb, np.zeros_like(frame.depth_m), (200, 200, 260, 260),
                         intrinsics=frame.intrinsics)
    with pytest.raises(MatcherError, match=r"\(N, 4\)"):
        matcher.find("Quacky", frame.rgb, frame.depth_m, np.zeros((3, 5)), intrinsics=frame.intrinsics)
    with pytest.raises(MatcherError, match="unknown scorer"):
        MatchConfig(scorer="knn")


def test_no_proposals_means_not_found(matcher: FewShotMatcher, scene_with_both: ViewFrame) -> None:
    frame = scene_with_both
    result = matcher.find("Quacky", frame.rgb, frame.depth_m, [], intrinsics=frame.intrinsics)
    assert not result.found and result.index is None and result.scores == ()


def test_views_made_by_another_model_are_re_embedded(tmp_path: Path, catalog: Catalog,
                                                     scene_with_both: ViewFrame) -> None:
    from toolkit.matcher.embedders import EfficientNetEmbedder

    path = tmp_path / "memory.sqlite"
    with ObjectMemory(path) as memory:
        memorise_lone(load_matcher(memory=memory), catalog, "Quacky", TARGET, seed=11)
    with ObjectMemory(path) as memory:
        baseline = FewShotMatcher(EfficientNetEmbedder(), memory, config=MatchConfig(scorer="cosine"))
        frame = scene_with_both
        result = baseline.find("Quacky", frame.rgb, frame.depth_m, proposals_of(frame),
                               intrinsics=frame.intrinsics)
        assert {v.model_id for v in memory.views("Quacky")} == {baseline.embedder.model_id}
        assert memory.views("Quacky")[0].embedding.shape == (1280,)  # type: ignore[union-attr]
        assert len(result.scores) == len(proposals_of(frame))
