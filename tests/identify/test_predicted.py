"""Identification by predicted positions and the operator's edits (§8.1.4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.geometry.camera import Camera, Exterior
from spg.identify.predicted import (
    AssignmentSource,
    EditKind,
    PredictedIdentification,
    identify_by_prediction,
    predict_pixels,
)

from .scenes import RASTER, make_cameras


def _frame_targets(rng: np.random.Generator, n: int = 14) -> np.ndarray:
    """Control targets of a frame around the origin, ≥ 50 mm apart."""
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = rng.uniform(-180, 180, size=3)
        if all(np.linalg.norm(p - q) > 50 for q in pts):
            pts.append(p)
    return np.array(pts)


def _moved(cam: Camera, shift_mm: float, turn_rad: float) -> Camera:
    """The same camera slightly moved (what the previous calibration no longer knows)."""
    e = cam.exterior
    ext = Exterior(e.Xc + shift_mm, e.Yc - shift_mm, e.Zc, e.omega + turn_rad, e.kappa, e.phi)
    return Camera(cam.interior, ext, cam.pixel)


def _calibration_scene(seed: int, spurious: int = 3, drop: tuple[int, ...] = (2, 9)):
    rng = np.random.default_rng(seed)
    nominal = make_cameras()[1]
    true = _moved(nominal, 5.0, 1e-3)
    X = _frame_targets(rng)
    ids = [f"C{k:02d}" for k in range(len(X))]
    pred = predict_pixels(nominal, RASTER, X, ids)
    keep = [k for k in range(len(X)) if k not in drop]
    det = true.project_pixel(X[keep]) + rng.normal(scale=0.2, size=(len(keep), 2))
    det = np.vstack([det, rng.uniform(0, 511, size=(spurious, 2))])
    labels = [ids[k] for k in keep] + [None] * spurious
    order = rng.permutation(len(det))
    return pred, det[order], [labels[o] for o in order], ids


@pytest.mark.parametrize("seed", range(5))
def test_a_slightly_moved_camera_is_still_identified(seed: int) -> None:
    pred, det, labels, _ = _calibration_scene(seed)
    assert pred.hidden == ()
    result = identify_by_prediction(det, pred.pixel, pred.ids, gate_px=8.0)
    names = result.names()
    for d, label in enumerate(labels):
        if label is None:
            assert d in result.unassigned or names.get(d) is None
        else:
            assert names[d] == label
    assert set(result.missing) == {"C02", "C09"}
    assert all(a.distance_px <= 8.0 for a in result.assignments)
    assert all(a.source is AssignmentSource.PREDICTED for a in result.assignments)
    assert not result.confirmed


def test_the_assignment_is_globally_optimal_not_nearest_neighbour() -> None:
    # det 0 is nearest to B, but only A is free for it if det 1 is to get B as well
    pred = np.array([[100.0, 100.0], [110.0, 100.0]])
    det = np.array([[106.0, 100.0], [116.0, 100.0]])
    result = identify_by_prediction(det, pred, ["A", "B"], gate_px=8.0)
    assert result.names() == {0: "A", 1: "B"}
    assert result.assignments[0].runner_up_px == pytest.approx(4.0)


def test_detections_beyond_the_gate_stay_unnamed() -> None:
    pred = np.array([[100.0, 100.0], [300.0, 300.0]])
    det = np.array([[100.5, 99.5], [320.0, 300.0], [50.0, 400.0]])
    result = identify_by_prediction(det, pred, ["A", "B"], gate_px=10.0)
    assert result.names() == {0: "A"}
    assert result.unassigned == (1, 2)
    assert result.missing == ("B",)


def test_empty_inputs() -> None:
    r = identify_by_prediction(np.empty((0, 2)), np.array([[1.0, 2.0]]), ["A"])
    assert r.assignments == () and r.missing == ("A",) and r.unassigned == ()
    r = identify_by_prediction(np.array([[1.0, 2.0]]), np.empty((0, 2)), [])
    assert r.assignments == () and r.unassigned == (0,)


def test_predict_pixels_hides_targets_behind_or_outside() -> None:
    cam = make_cameras()[0]
    ahead = np.zeros(3)
    behind = 2 * cam.exterior.centre  # on the far side of the perspective centre
    aside = np.array([0.0, 2000.0, 0.0])  # in front, outside the field of view
    pred = predict_pixels(cam, RASTER, np.vstack([ahead, behind, aside]), ["in", "back", "side"])
    assert pred.ids == ("in",)
    assert set(pred.hidden) == {"back", "side"}
    np.testing.assert_allclose(pred.pixel, cam.project_pixel(ahead[None, :]))
    assert not pred.pixel.flags.writeable
    edge = cam.project_pixel(ahead[None, :])
    wide = predict_pixels(cam, RASTER, ahead[None, :], ["in"], margin_px=float(edge[0, 0]) + 1)
    assert wide.ids == () and wide.hidden == ("in",)


def test_predict_pixels_validates_its_input() -> None:
    cam = make_cameras()[0]
    with pytest.raises(InputError, match="ids"):
        predict_pixels(cam, RASTER, np.zeros((2, 3)), ["a"])
    with pytest.raises(InputError, match="duplicate"):
        predict_pixels(cam, RASTER, np.zeros((2, 3)), ["a", "a"])
    with pytest.raises(InputError, match="margin"):
        predict_pixels(cam, RASTER, np.zeros((1, 3)), ["a"], margin_px=-1)
    with pytest.raises(ShapeError):
        predict_pixels(cam, RASTER, np.zeros((1, 2)), ["a"])
    empty = predict_pixels(cam, RASTER, np.empty((0, 3)), [])
    assert empty.ids == () and empty.pixel.shape == (0, 2)


def test_identify_validates_its_input() -> None:
    with pytest.raises(InputError, match="gate_px"):
        identify_by_prediction(np.zeros((1, 2)), np.zeros((1, 2)), ["a"], gate_px=0)
    with pytest.raises(InputError, match="target_ids"):
        identify_by_prediction(np.zeros((1, 2)), np.zeros((2, 2)), ["a"])
    with pytest.raises(InputError, match="non-empty"):
        identify_by_prediction(np.zeros((1, 2)), np.zeros((1, 2)), [""])
    with pytest.raises(ShapeError):
        identify_by_prediction(np.zeros((1, 3)), np.zeros((1, 2)), ["a"])
    with pytest.raises(ShapeError):
        identify_by_prediction(np.array([[np.nan, 0.0]]), np.zeros((1, 2)), ["a"])


@pytest.fixture
def proposal() -> PredictedIdentification:
    pred = np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 100.0]])
    det = np.array([[101.0, 100.0], [199.0, 101.0], [250.0, 400.0], [300.0, 99.0]])
    return identify_by_prediction(det, pred, ["A", "B", "C"], gate_px=5.0)


def test_proposal(proposal: PredictedIdentification) -> None:
    assert proposal.names() == {0: "A", 1: "B", 3: "C"}
    assert proposal.unassigned == (2,)
    ids, px = proposal.named_positions()
    assert ids == ("A", "B", "C")
    np.testing.assert_allclose(px, proposal.detected_px[[0, 1, 3]])


def test_rename_moves_a_name_and_shows_the_displaced_detection(
    proposal: PredictedIdentification,
) -> None:
    edited = proposal.rename(2, "B")
    assert edited.names() == {0: "A", 2: "B", 3: "C"}
    assert edited.unassigned == (1,)
    new = next(a for a in edited.assignments if a.detection == 2)
    assert new.source is AssignmentSource.OPERATOR
    assert new.distance_px == pytest.approx(np.hypot(50.0, 300.0))
    assert edited.edits[-1].kind is EditKind.RENAME and edited.edits[-1].previous_id is None
    # the original is untouched
    assert proposal.names() == {0: "A", 1: "B", 3: "C"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        proposal.confirmed = True  # type: ignore[misc]


def test_rename_to_a_target_without_prediction(proposal: PredictedIdentification) -> None:
    edited = proposal.rename(2, "Z9")
    assert edited.names()[2] == "Z9"
    a = next(a for a in edited.assignments if a.detection == 2)
    assert np.isnan(a.distance_px)
    assert edited.missing == ()


def test_eliminate_then_restore_by_renaming(proposal: PredictedIdentification) -> None:
    gone = proposal.eliminate(2)
    assert gone.eliminated == (2,) and gone.unassigned == ()
    named_gone = gone.eliminate(0)
    assert named_gone.missing == ("A",)
    assert named_gone.edits[-1].previous_id == "A"
    back = named_gone.rename(0, "A")
    assert back.eliminated == (2,) and back.names()[0] == "A"
    with pytest.raises(InputError, match="already eliminated"):
        gone.eliminate(2)


def test_confirm_and_later_edits(proposal: PredictedIdentification) -> None:
    ok = proposal.eliminate(2).confirm()
    assert ok.confirmed
    assert [e.kind for e in ok.edits] == [EditKind.ELIMINATE, EditKind.CONFIRM]
    assert not ok.rename(1, "C").confirmed


def test_edits_reject_bad_input(proposal: PredictedIdentification) -> None:
    with pytest.raises(InputError, match="no detection 9"):
        proposal.rename(9, "A")
    with pytest.raises(InputError, match="index"):
        proposal.eliminate(True)
    with pytest.raises(InputError, match="non-empty"):
        proposal.rename(0, "")
    nothing = identify_by_prediction(np.zeros((1, 2)), np.empty((0, 2)), [])
    with pytest.raises(InputError, match="nothing to confirm"):
        nothing.confirm()


def test_an_inconsistent_result_cannot_be_built(proposal: PredictedIdentification) -> None:
    with pytest.raises(InputError, match="exactly once"):
        dataclasses.replace(proposal, unassigned=())
    twice = (proposal.assignments[0], dataclasses.replace(proposal.assignments[0], detection=2))
    with pytest.raises(InputError, match="more than one"):
        dataclasses.replace(
            proposal, assignments=(*twice, *proposal.assignments[1:]), unassigned=()
        )


def test_works_with_a_moved_camera_predicted_from_the_old_one() -> None:
    """§8.1.2: a camera that moved a lot shows as many missing targets, not wrong names."""
    rng = np.random.default_rng(11)
    nominal = make_cameras()[1]
    moved = _moved(nominal, 0.0, 0.03)  # 1.7° — tens of pixels
    X = _frame_targets(rng)
    ids = [f"C{k:02d}" for k in range(len(X))]
    pred = predict_pixels(nominal, RASTER, X, ids)
    det = moved.project_pixel(X)
    result = identify_by_prediction(det, pred.pixel, pred.ids, gate_px=8.0)
    assert len(result.assignments) == 0
    assert len(result.missing) == len(pred.ids)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_naming_follows_the_detections_when_they_are_reordered(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pred = rng.uniform(0, 511, size=(10, 2))
    det = np.vstack(
        [pred[:8] + rng.normal(scale=2.0, size=(8, 2)), rng.uniform(0, 511, size=(3, 2))]
    )
    ids = [f"T{k}" for k in range(10)]
    a = identify_by_prediction(det, pred, ids, gate_px=6.0)
    perm = rng.permutation(len(det))
    b = identify_by_prediction(det[perm], pred, ids, gate_px=6.0)
    assert {perm[d]: n for d, n in b.names().items()} == a.names()
    assert all(x.distance_px <= 6.0 for x in a.assignments)
    assert len(a.assignments) + len(a.unassigned) == len(det)
