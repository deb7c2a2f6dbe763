"""Identification episodes: the hard tier puts a twin of the target in play, under its case's nuisance."""

from __future__ import annotations

import pytest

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
