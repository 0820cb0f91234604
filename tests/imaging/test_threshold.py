"""Thresholding through the look-up table (§4.2.3), gain/offset remapping (§9.5), suggestions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.imaging.threshold import (
    Polarity,
    ThresholdMethod,
    ThresholdTable,
    binary_view,
    remap_gain_offset,
    suggest_threshold,
    target_count_curve,
    threshold_lut,
    weight_lut,
)


def test_lut_marks_levels_at_or_above_t_bright_and_at_or_below_dark() -> None:
    lut = threshold_lut(100)
    assert lut[99] == 0 and lut[100] == 255 and lut[255] == 255 and lut[0] == 0
    dark = threshold_lut(100, Polarity.DARK)
    assert dark[100] == 255 and dark[101] == 0 and dark[0] == 255


@given(st.integers(0, 255), st.sampled_from(list(Polarity)))
@settings(max_examples=40, deadline=None)
def test_binary_view_is_the_lut_applied(t: int, polarity: Polarity) -> None:
    rng = np.random.default_rng(t)
    image = rng.integers(0, 256, (9, 11), dtype=np.uint8)
    want = (image >= t) if polarity is Polarity.BRIGHT else (image <= t)
    np.testing.assert_array_equal(binary_view(image, t, polarity), np.where(want, 255, 0))


def test_weights_subtract_the_threshold_and_zero_negatives() -> None:
    w = weight_lut(50)
    assert w[49] == 0 and w[50] == 0 and w[51] == 1 and w[255] == 205
    d = weight_lut(50, Polarity.DARK)
    assert d[51] == 0 and d[50] == 0 and d[0] == 50


@pytest.mark.parametrize("bad", [-1, 256, 12.5, "7", None, True])
def test_thresholds_outside_0_255_or_not_whole_are_rejected(bad: object) -> None:
    with pytest.raises(InputError, match="threshold"):
        threshold_lut(bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="threshold"):
        binary_view(np.zeros((2, 2), np.uint8), bad)  # type: ignore[arg-type]


def test_whole_float_threshold_is_accepted() -> None:
    assert threshold_lut(12.0)[12] == 255  # type: ignore[arg-type]


def test_gain_offset_remap_follows_the_formula() -> None:
    image = np.arange(256, dtype=np.uint8).reshape(16, 16)
    out = remap_gain_offset(image, 0.5, 40)
    want = np.clip(np.rint((np.arange(256) - 40) * 0.5), 0, 255).reshape(16, 16)
    np.testing.assert_array_equal(out, want)
    # Stopping down: a dim object falls below a threshold that the bright target still passes.
    assert remap_gain_offset(np.array([[60, 240]], np.uint8), 0.6, 50).tolist() == [[6, 114]]
    with pytest.raises(InputError, match="gain"):
        remap_gain_offset(image, 0.0)
    with pytest.raises(InputError, match="offset"):
        remap_gain_offset(image, 1.0, 300)


def _spots(levels: list[int], background: int = 20) -> np.ndarray:
    image = np.full((60, 80), background, np.uint8)
    for k, level in enumerate(levels):
        r, c = 10 + 20 * (k // 3), 12 + 25 * (k % 3)
        image[r - 1 : r + 2, c - 1 : c + 2] = level // 2
        image[r, c - 1 : c + 2] = level
        image[r - 1 : r + 2, c] = level
    return image


def test_otsu_splits_targets_from_background() -> None:
    image = _spots([200] * 6)
    s = suggest_threshold(image, ThresholdMethod.OTSU)
    assert 20 < s.threshold <= 200 and s.method is ThresholdMethod.OTSU
    dark = suggest_threshold(255 - image, ThresholdMethod.OTSU, Polarity.DARK)
    assert 255 - 200 <= dark.threshold < 255 - 20


def test_plateau_picks_the_middle_of_the_longest_constant_count() -> None:
    image = _spots([200] * 6)
    s = suggest_threshold(image, ThresholdMethod.PLATEAU)
    counts = target_count_curve(image)
    assert counts[s.threshold] == 6
    lo, hi = s.plateau
    assert np.all(counts[lo : hi + 1] == 6) and s.threshold == (lo + hi) // 2
    assert counts[21] == 6 and counts[201] == 0


def test_plateau_respects_the_size_gate() -> None:
    image = _spots([200] * 5)
    image[50:58, 60:78] = 150  # a large bright surface
    gated = suggest_threshold(image, min_size=(2, 2), max_size=(6, 6))
    assert target_count_curve(image, min_size=(2, 2), max_size=(6, 6))[gated.threshold] == 5


def test_uniform_or_targetless_images_give_a_clear_error() -> None:
    with pytest.raises(InputError, match="uniform"):
        suggest_threshold(np.full((5, 5), 9, np.uint8))
    image = np.zeros((5, 5), np.uint8)
    image[:, 2:] = 100
    with pytest.raises(InputError, match="size gate"):
        suggest_threshold(image, min_size=(4, 4), max_size=(4, 4))


def test_threshold_table_per_camera_defaults() -> None:
    table = ThresholdTable({"cam1": 120, "cam2": 90}, fallback=100)
    assert table.for_camera("cam2") == 90 and table.for_camera("cam3") == 100
    with pytest.raises(InputError, match="cam3"):
        ThresholdTable({"cam1": 120}).for_camera("cam3")
    with pytest.raises(InputError, match=r"defaults\[cam1\]"):
        ThresholdTable({"cam1": 300})
