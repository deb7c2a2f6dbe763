"""The occlusion augmentation: a band of the object hidden, the rest re-framed, its size shrunk alike."""

from __future__ import annotations

import numpy as np

from toolkit.matcher.occlusion import HIDDEN_SHARE, occlude_crops


def _crops(n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros((n, 5, 64, 64), np.float32)
    x[:, :3, 8:56, 16:48] = 0.3  # the object: a 32 x 48 px block, as crop_tensor centres it
    x[:, 3, 8:56, 16:48] = 0.1
    x[:, 4, 8:56, 16:48] = 1.0
    return x, np.full((n, 2), [np.log(0.5), np.log(0.75)], np.float32)


def test_a_hidden_band_shrinks_one_side_of_the_box_and_the_size_features_alike() -> None:
    x, s = _crops(40)
    out, sizes = occlude_crops(x, s, np.random.default_rng(0), share=1.0)
    assert out.shape == x.shape and out.dtype == x.dtype
    shrink = np.exp(sizes - s)
    for k in range(len(x)):
        wide, tall = shrink[k]
        assert (wide == 1.0) != (tall == 1.0)  # one side only
        assert 1 - HIDDEN_SHARE[1] - 0.05 <= min(wide, tall) <= 1 - HIDDEN_SHARE[0] + 0.05
        ys, xs = np.nonzero(out[k, 4] > 0.5)
        # Re-framed like a crop of the visible part: it fills the window with the crop's margin.
        assert max(xs.max() - xs.min(), ys.max() - ys.min()) + 1 >= 0.7 * 64
        assert set(np.unique(out[k, 4])) <= {0.0, 1.0}
    assert np.array_equal(occlude_crops(x, s, np.random.default_rng(0), share=1.0)[0], out)


def test_share_zero_changes_nothing() -> None:
    x, s = _crops(5)
    out, sizes = occlude_crops(x, s, np.random.default_rng(1), share=0.0)
    assert np.array_equal(out, x) and np.array_equal(sizes, s)


def test_the_training_config_checks_the_share_and_training_light_can_be_tinted() -> None:
    import pytest

    from toolkit.errors import ConfigError
    from toolkit.matcher.train import MatcherTrainConfig
    from toolkit.sim.appearance import sample_lighting

    with pytest.raises(ConfigError, match="occlude_share"):
        MatcherTrainConfig(occlude_share=1.5)
    white = sample_lighting(np.random.default_rng(3))
    tinted = sample_lighting(np.random.default_rng(3), tint=0.25)
    assert white.tint_rgb == (1.0, 1.0, 1.0) and max(tinted.tint_rgb) == 1.0 and min(tinted.tint_rgb) >= 0.75
