"""Depth in whole millimetres: the one definition (depth_to_millimetres / depth_from_millimetres)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.perception.observation import depth_from_millimetres, depth_to_millimetres


def test_whole_millimetres_are_a_fixed_point() -> None:
    mm = np.arange(0, 65536, dtype=np.uint16).reshape(256, 256)
    depth = depth_from_millimetres(mm)
    assert depth.dtype == np.float32
    assert np.array_equal(depth_to_millimetres(depth), mm)
    assert np.array_equal(depth_from_millimetres(depth_to_millimetres(depth)), depth)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_out_of_range_readings_become_zero_in_range_ones_round(dtype: type) -> None:
    depth = np.array([[np.nan, -0.5, np.inf, -np.inf, 70.0, 0.0, 0.0004, 0.0006, 65.535, -0.0004]], dtype)
    assert depth_to_millimetres(depth).tolist() == [[0, 0, 0, 0, 0, 0, 0, 1, 65535, 0]]
    # All in range: the path that skips the masking gives the same values.
    assert depth_to_millimetres(depth[:, 5:9]).tolist() == [[0, 0, 1, 65535]]


def test_inputs_are_left_as_they_are() -> None:
    depth = np.array([[0.0014, np.nan, 80.0]], np.float32)
    mm = np.array([[1, 2]], np.uint16)
    before = depth.copy()
    depth_to_millimetres(depth)
    metres = depth_from_millimetres(mm)
    assert np.array_equal(depth, before, equal_nan=True) and mm.tolist() == [[1, 2]]
    assert metres.tolist() == [[np.float32(0.001), np.float32(0.002)]]


def test_an_empty_image_stays_empty() -> None:
    assert depth_to_millimetres(np.zeros((0, 4), np.float32)).shape == (0, 4)
