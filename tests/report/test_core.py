"""The JSON documents of the core commands: NaN is null, the keys of issue 2."""

from __future__ import annotations

import math

from spg.geometry.alignment import align
from spg.report.core import align_json, json_number


def test_json_number_is_null_for_what_could_not_be_computed() -> None:
    assert json_number(1.5) == 1.5 and type(json_number(2)) is float
    assert json_number(math.nan) is None and json_number(math.inf) is None


def test_align_json_keys() -> None:
    out = align_json(align((0.0, 0.0, 0.0), (0.0, 0.0, 100.0), None))
    assert list(out) == [
        "translation",
        "alpha_deg",
        "beta_deg",
        "collimator_deg",
        "six_dof",
        "entry_after",
    ]
    assert out["collimator_deg"] is None
    assert list(out["six_dof"]) == ["translation", "alpha_deg", "beta_deg", "gamma_deg"]
