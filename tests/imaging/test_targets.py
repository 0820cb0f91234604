"""The per-target record and its quality flags."""

from __future__ import annotations

import numpy as np

from spg.imaging.targets import FlagRules, TargetFlag, TargetList, flag_targets


def _flags(boxes, area, peak, shape=(100, 100), zero=None, rules=None):
    b = np.array(boxes, dtype=np.int64)
    z = np.zeros(len(b), bool) if zero is None else np.array(zero)
    return flag_targets(b, np.array(area), np.array(peak), z, shape, 255, rules).tolist()


def test_each_flag_fires_on_its_condition() -> None:
    flags = _flags(
        [[10, 10, 4, 4], [0, 50, 3, 3], [40, 40, 3, 3], [60, 10, 12, 3], [80, 80, 6, 6]],
        [13, 9, 9, 30, 10],
        [200, 200, 255, 200, 200],
    )
    assert flags == [
        0,
        TargetFlag.TOUCHES_BORDER,
        TargetFlag.SATURATED,
        TargetFlag.ELONGATED,
        TargetFlag.MERGED,  # 10 of 36 pixels: a sparse extent
    ]


def test_touching_or_overlapping_extents_are_merged_both_ways() -> None:
    flags = _flags(
        [[10, 10, 4, 4], [14, 12, 3, 3], [30, 30, 3, 3], [50, 50, 5, 5], [52, 53, 5, 5]],
        [16, 9, 9, 25, 25],
        [100] * 5,
    )
    assert flags == [TargetFlag.MERGED, TargetFlag.MERGED, 0, TargetFlag.MERGED, TargetFlag.MERGED]


def test_zero_sum_and_custom_rules() -> None:
    assert _flags([[10, 10, 3, 3]], [9], [80], zero=[True]) == [TargetFlag.ZERO_SUM]
    strict = FlagRules(elongation=1.2, fill=0.9)
    assert _flags([[10, 10, 4, 3]], [10], [80], rules=strict) == [
        TargetFlag.ELONGATED | TargetFlag.MERGED
    ]


def test_record_and_json_form() -> None:
    targets = TargetList(
        xy=np.array([[3.25, 4.5]]),
        boxes=np.array([[2, 3, 3, 4]]),
        area=np.array([9]),
        sum=np.array([410.0]),
        peak=np.array([255]),
        flags=np.array([int(TargetFlag.SATURATED | TargetFlag.MERGED)]),
        refined=np.array([True]),
        xy_cog=np.array([[3.3, 4.4]]),
    )
    assert len(targets) == 1
    t = targets[0]
    assert (t.x, t.y, t.left, t.top, t.width, t.height) == (3.25, 4.5, 2, 3, 3, 4)
    d = next(iter(targets)).as_dict()
    assert d["flags"] == ["saturated", "merged"] and d["refined"] is True
    assert set(targets.as_dicts()[0]) >= {
        "x",
        "y",
        "width",
        "height",
        "area",
        "sum",
        "peak",
        "flags",
    }
    assert TargetFlag.NONE.names() == []
