"""Background distractors: drawing, placement and validation."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError
from spg.imaging.distractors import (
    DiffuseSurface,
    GlossyReflection,
    SunPatch,
    distractor_boxes,
    draw_distractors,
    random_distractors,
)


def test_surfaces_paint_over_and_highlights_add() -> None:
    square = [[10, 10], [30, 10], [30, 30], [10, 30]]
    streak = GlossyReflection((60, 20), 30, 4, 0, 100)
    out = draw_distractors((40, 80), [DiffuseSurface(square, 40), streak], 5.0)
    assert out[20, 20] == pytest.approx(40) and out[2, 2] == pytest.approx(5)
    assert out[20, 60] == pytest.approx(105) and out[20, 79] == pytest.approx(5)
    assert out[20, 48] < 105  # the ends fall off gradually
    sun = draw_distractors((40, 80), [SunPatch(square, 400, 2.0)], 5.0)
    assert sun[20, 20] == pytest.approx(400, rel=1e-3) and 5 < sun[20, 9] < 400


def test_boxes_and_random_placement_keep_clear_of_targets() -> None:
    boxes = distractor_boxes([GlossyReflection((50, 40), 20, 3, 45, 90)])
    assert boxes.tolist() == [[40, 30, 21, 21]]
    avoid = np.array([[100, 100, 10, 10], [300, 200, 12, 12]])
    rng = np.random.default_rng(3)
    for _ in range(5):
        ds = random_distractors(rng, 512, 512, avoid=avoid)
        for b in distractor_boxes(ds):
            for a in avoid:
                assert not (
                    b[0] < a[0] + a[2]
                    and a[0] < b[0] + b[2]
                    and b[1] < a[1] + a[3]
                    and a[1] < b[1] + b[3]
                )
    none = random_distractors(rng, 100, 100, surfaces=0, glossy=0, sun=False)
    assert none == ()


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: DiffuseSurface([[0, 0], [1, 1]], 10), "polygon"),
        (lambda: DiffuseSurface([[0, 0], [1, 1], [0, 1]], -1), "level"),
        (lambda: GlossyReflection((0, 0), 0, 3, 0, 10), "length"),
        (lambda: GlossyReflection((0, np.nan), 10, 3, 0, 10), "centre"),
        (lambda: SunPatch([[0, 0], [1, 1], [0, 1]], 10, -2), "softness"),
    ],
)
def test_bad_distractors_are_rejected(make, field: str) -> None:
    with pytest.raises(InputError, match=field):
        make()
