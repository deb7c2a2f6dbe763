"""The spatial-relation step: parsing a phrase, reading places from depth, picking a candidate."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.model.relations import (
    best_query,
    box_places,
    candidates,
    parse_relation,
    pick_candidate,
)


@pytest.mark.parametrize(
    ("phrase", "expected"),
    [
        ("the cup to the left of the bowl", ("left_of", "the cup", "the bowl")),
        # "on the left of" is binary although "on the left" is a superlative cue.
        ("the mug on the left of the tray", ("left_of", "the mug", "the tray")),
        ("the box behind the hand soap", ("behind", "the box", "the hand soap")),
        ("the can by the bowl", ("next_to", "the can", "the bowl")),
        ("the bottle closest to the plate", ("next_to", "the bottle", "the plate")),
        ("the red one closest to me", ("frontmost", "the red one", None)),
        ("the food on the far left", ("leftmost", "the food", None)),
        ("the leftmost white one", ("leftmost", "the white one", None)),
        ("The toy at the very back", ("backmost", "The toy", None)),
        ("the green mug", None),
        ("the book with the white pages", None),
        # A cue with nothing on one side is no relation to resolve.
        ("left of the bowl", None),
    ],
)
def test_parse_relation(phrase: str, expected: tuple[str, str, str | None] | None) -> None:
    parsed = parse_relation(phrase)
    assert (None if parsed is None else (parsed.relation, parsed.head, parsed.landmark)) == expected


def test_what_each_reading_leaves_out() -> None:
    binary = parse_relation("the cup left of the bowl")
    assert binary is not None and binary.cue == (8, 15)
    assert binary.left_out("head") == (8, 24)  # the cue and the landmark
    assert binary.left_out("landmark") == (0, 15)  # the head and the cue
    superlative = parse_relation("the food on the left")
    assert superlative is not None and superlative.left_out("head") == (9, 20)


def test_box_places_read_the_near_depth_inside_each_box() -> None:
    depth = np.full((40, 60), 1.0, dtype=np.float32)
    depth[10:30, 10:20] = 0.5  # an object in front of a table at 1 m
    depth[:, 40:] = 0.0  # no reading
    near, far, unseen = box_places(np.array([[8, 8, 22, 32], [25, 5, 35, 35], [42, 5, 58, 35]]), depth)
    assert near.column_px == 15 and near.bottom_px == 32 and near.depth_m == pytest.approx(0.5)
    assert far.depth_m == pytest.approx(1.0)
    assert unseen.depth_m == float("inf")


def test_candidates_are_the_queries_near_the_best_coverage() -> None:
    assert candidates(np.array([0.9, 0.7, 0.5, 0.0])) == [0, 1]
    assert candidates(np.zeros(3)) == []
    assert candidates(np.zeros(0)) == []


def test_the_landmark_is_the_best_covering_query_if_any_covers_it() -> None:
    assert best_query(np.array([0.1, 0.6, 0.3])) == 1
    assert best_query(np.zeros(3)) is None
    assert best_query(np.zeros(0)) is None


def _scene() -> tuple[list, np.ndarray]:
    # Three cups in a row left to right at depths 0.6, 0.8, 0.7 m, and a bowl (query 3) between
    # the second and the third; query 4 is the bowl again, seen by another proposal.
    boxes = np.array(
        [[0, 10, 10, 20], [25, 10, 35, 20], [60, 10, 70, 20], [40, 10, 50, 20], [41, 10, 50, 21]], dtype=float
    )
    depth = np.zeros((30, 80), dtype=np.float32)
    for (x0, y0, x1, y1), d in zip(boxes.astype(int), (0.6, 0.8, 0.7, 0.9, 0.9), strict=True):
        depth[y0:y1, x0:x1] = d
    return box_places(boxes, depth), np.array([0.9, 0.8, 0.85, 0.1, 0.1])


def test_superlatives_take_the_extreme_candidate() -> None:
    places, mass = _scene()
    cups = [0, 1, 2]
    assert pick_candidate("leftmost", cups, places, mass, None) == 0
    assert pick_candidate("rightmost", cups, places, mass, None) == 2
    assert pick_candidate("frontmost", cups, places, mass, None) == 0
    assert pick_candidate("backmost", cups, places, mass, None) == 1


def test_binary_relations_keep_what_fits_the_landmark() -> None:
    places, mass = _scene()
    cups_and_bowl = [0, 1, 2, 4]  # the bowl's second box slipped into the candidates
    # Left of the bowl: cups 0 and 1; cup 0 covers the head best.
    assert pick_candidate("left_of", cups_and_bowl, places, mass, landmark=3) == 0
    # Right of it: cup 2 only; the bowl's own second box is not a candidate.
    assert pick_candidate("right_of", cups_and_bowl, places, mass, landmark=3) == 2
    assert pick_candidate("in_front_of", [1], places, mass, landmark=3) == 1
    assert pick_candidate("next_to", cups_and_bowl, places, mass, landmark=3) == 1  # 15 px vs 20 px
    # Nothing stands behind the bowl, and a binary relation without a landmark picks nothing.
    assert pick_candidate("behind", cups_and_bowl, places, mass, landmark=3) is None
    assert pick_candidate("left_of", cups_and_bowl, places, mass, landmark=None) is None
    assert pick_candidate("leftmost", [], places, mass, None) is None
