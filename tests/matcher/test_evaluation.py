"""Identification episodes: the hard tier puts a twin of the target in play, under its case's nuisance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from toolkit.boxes import iou_xyxy
from toolkit.matcher.evaluation import HARD_CASES, OCCLUDED_VISIBLE, build_episode, build_hard_episode
from toolkit.sim.cameras import VIEW_NAMES, novel_camera_poses
from toolkit.sim.catalog import Catalog


def _seen(view, catalog_id: str) -> float:  # type: ignore[no-untyped-def]
    return max((b.visible_fraction for b in view.frame.boxes if b.catalog_id == catalog_id), default=0.0)


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 3, 4, 6])
def test_a_hard_episode_has_the_twin_in_the_query_and_the_absent_scene(catalog: Catalog, index: int) -> None:
    episode = next(
        e
        for i in range(index, index + 4 * len(HARD_CASES), len(HARD_CASES))
        if (e := build_hard_episode(i, catalog)) is not None
    )
    twin_kind, nuisance = HARD_CASES[index]
    assert (episode.tier, episode.twin_kind, episode.nuisance) == ("hard", twin_kind, nuisance)
    (twin,) = episode.distractor_ids
    assert twin.startswith(f"{episode.target_id}@{twin_kind}-")
    assert _seen(episode.query, twin) >= 0.3 and _seen(episode.absent, twin) >= 0.3
    assert episode.absent.target_box is None and episode.query.target_box is not None
    assert len(episode.memory_crops) == len(VIEW_NAMES)
    target_seen = _seen(episode.query, episode.target_id)
    if nuisance == "occluded":
        assert OCCLUDED_VISIBLE[0] <= target_seen <= OCCLUDED_VISIBLE[1]
    if nuisance == "novel_view":
        assert episode.query.frame.view in {c.name for c in novel_camera_poses()}
    else:
        assert episode.query.frame.view in VIEW_NAMES
    assert bool(episode.lighting) == (nuisance == "lighting")
    again = build_hard_episode(_index_of(episode), catalog)  # deterministic
    assert again is not None and again.query.target_box == episode.query.target_box


def _index_of(episode) -> int:  # type: ignore[no-untyped-def]
    from toolkit.matcher.dataset import EVAL_SEED_BASE
    from toolkit.matcher.evaluation import HARD_SEED_OFFSET

    return (episode.seed - EVAL_SEED_BASE - HARD_SEED_OFFSET) // 10


def test_easy_and_hard_episodes_use_seeds_of_their_own(catalog: Catalog) -> None:
    easy = build_episode(0, catalog)
    assert easy is not None and (easy.tier, easy.case) == ("easy", "easy")
    hard = build_hard_episode(1, catalog)
    assert hard is not None and hard.seed != easy.seed and hard.case == "same_shape+none"


def test_an_answer_is_right_when_its_mask_is_mostly_the_target(catalog: Catalog) -> None:
    # Index 2: a marker pen half hidden by a coffee can in front of it, seen as two pieces,
    # one on each side. Each piece is the pen (a grasp takes it), though neither box covers
    # half of the pen's visible box; a proposal of the can and a piece together is not.
    episode = build_hard_episode(2, catalog)
    assert episode is not None and episode.nuisance == "occluded"
    query = episode.query
    truth = query.frame.truth
    assert query.target is not None and query.target_box is not None
    occluder = max(b.index for b in truth.boxes)  # with_occluder adds it last
    share = [float(np.mean(truth.instance_mask[p.mask] == query.target.index + 1)) for p in query.proposals]
    right = [k for k in range(len(query.proposals)) if query.correct(k)]
    assert right == [k for k, v in enumerate(share) if v > 0.5] and query.target_proposed
    assert any(iou_xyxy(query.proposals[k].box_xyxy, query.target_box) < 0.5 for k in right)
    in_front = max(range(len(query.proposals)),
                   key=lambda k: int((query.proposals[k].mask & (truth.instance_mask == occluder + 1)).sum()))
    assert not query.correct(in_front)
    piece, can = query.proposals[right[0]], query.proposals[in_front]
    assert can.mask.sum() > piece.mask.sum()
    merged = replace(piece, mask=piece.mask | can.mask, box_xyxy=_union(piece.box_xyxy, can.box_xyxy))
    assert not replace(query, proposals=(merged,)).correct(0)
    assert not any(episode.absent.correct(k) for k in range(len(episode.absent.proposals)))


def _union(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
