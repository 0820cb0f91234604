"""The 7-parameter similarity transform and its closed form (Eq. 8.1-8.2, §8.5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.geometry.rotation import (
    matrix_from_axis_angle,
)
from spg.geometry.similarity import FrameMismatch, Similarity
from spg.geometry.similarity_fit import SimilarityFit, fit_similarity

finite = {"allow_nan": False, "allow_infinity": False}
SIGMA = 0.3  # mm


def reference_targets(rng: np.random.Generator, n: int = 8) -> np.ndarray:
    """Reference targets on a head: within ±90 mm of the centre, scan frame (mm)."""
    return rng.uniform(-90.0, 90.0, size=(n, 3)) + np.array([250.0, 250.0, 120.0])


def truth(angle_deg: float = 130.0) -> Similarity:
    R = matrix_from_axis_angle(math.radians(angle_deg) * np.array([0.48, -0.6, 0.64]))
    return Similarity(1.004, R, np.array([-210.0, 35.0, 1700.0]), "scan", "beam")


def fit(old: np.ndarray, new: np.ndarray, **kwargs: object) -> SimilarityFit:
    return fit_similarity(old, new, source="scan", target="beam", **kwargs)  # type: ignore[arg-type]


# --- frames and the transform object -----------------------------------------------------------


def test_frames_chain_and_mismatches_raise() -> None:
    beam_from_scan = truth()
    room_from_beam = Similarity(
        1.0, matrix_from_axis_angle([0, 0, 0.3]), [1.0, 2.0, 3.0], "beam", "room"
    )
    room_from_scan = room_from_beam @ beam_from_scan
    assert room_from_scan.name == "room_from_scan"
    p = np.array([[1.0, 2.0, 3.0], [-40.0, 5.0, 9.0]])
    np.testing.assert_allclose(
        room_from_scan.apply(p), room_from_beam.apply(beam_from_scan.apply(p))
    )
    with pytest.raises(FrameMismatch, match="beam_from_scan after room_from_beam"):
        beam_from_scan @ room_from_beam
    with pytest.raises(FrameMismatch):
        beam_from_scan.compose(beam_from_scan)
    fitted = fit(
        reference_targets(np.random.default_rng(0)),
        np.zeros((8, 3)) + 1.0 + reference_targets(np.random.default_rng(0)),
    )
    with pytest.raises(FrameMismatch):
        fitted.transform @ room_from_beam
    assert isinstance(FrameMismatch("x"), InputError)


@settings(max_examples=60)
@given(
    st.floats(0.5, 2.0, **finite),
    st.lists(st.floats(-3.0, 3.0, **finite), min_size=3, max_size=3),
    st.lists(st.floats(-1e3, 1e3, **finite), min_size=3, max_size=3),
)
def test_transform_and_inverse_round_trip(s: float, rotvec: list[float], t: list[float]) -> None:
    T = Similarity(s, matrix_from_axis_angle(np.array(rotvec)), np.array(t), "scan", "beam")
    p = np.array([[1.0, 2.0, 3.0], [100.0, -50.0, 20.0]])
    inv = T.inverse()
    assert inv.source == "beam" and inv.target == "scan"
    np.testing.assert_allclose(inv.apply(T.apply(p)), p, atol=1e-9)
    identity = inv @ T
    assert identity.scale == pytest.approx(1.0)
    np.testing.assert_allclose(identity.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(identity.as_matrix()[:3, 3], 0.0, atol=1e-9)
    h = np.column_stack([p, np.ones(2)]) @ T.as_matrix().T
    np.testing.assert_allclose(h[:, :3], T.apply(p), atol=1e-9)


def test_translation_convention() -> None:
    T = Similarity(2.0, matrix_from_axis_angle([0, 0, math.pi / 2]), [10.0, 0.0, 0.0], "a", "b")
    # new = t + s·R·old: (1, 0, 0) → R → (0, 1, 0) → ×2 → (0, 2, 0) → +t → (10, 2, 0).
    np.testing.assert_allclose(T.apply([[1.0, 0.0, 0.0]]), [[10.0, 2.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(Similarity.identity("a").apply([[1.0, 2.0, 3.0]]), [[1, 2, 3]])
    np.testing.assert_allclose(T.rodrigues, [0.0, 0.0, 2.0], atol=1e-12)  # 2·tan(45°)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"scale": 0.0}, "scale"),
        ({"scale": math.nan}, "scale"),
        ({"rotation": 2 * np.eye(3)}, "rotation"),
        ({"rotation": np.diag([1.0, 1.0, -1.0])}, "rotation"),  # a reflection
    ],
)
def test_invalid_similarity_rejected(kwargs: dict[str, object], field: str) -> None:
    base: dict[str, object] = {
        "scale": 1.0,
        "rotation": np.eye(3),
        "translation": np.zeros(3),
        "source": "a",
        "target": "b",
    }
    base.update(kwargs)
    with pytest.raises(InputError) as info:
        Similarity(**base)  # type: ignore[arg-type]
    assert info.value.field == field


def test_similarity_is_frozen() -> None:
    T = truth()
    with pytest.raises(AttributeError):
        T.scale = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        T.rotation[0, 0] = 2.0
