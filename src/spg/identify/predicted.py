"""Identification of targets by their predicted image positions, with operator confirmation
(§8.1.2, §8.1.4, §8.3, §9.6).

The known targets (control targets of the frame, the chair's targets) are projected with the
station's previous calibration — or its nominal geometry on first use — into the image
(:func:`predict_pixels`).  Each detected target is then named by an optimal one-to-one assignment
to the predictions (:func:`identify_by_prediction`): detections farther than a gate from every
prediction stay unnamed (non-targets, to be eliminated), predictions without a detection are
reported missing.  "The names of the targets are displayed and verified if correct, otherwise the
operator manually enters the number of each target.  It is possible at this stage to eliminate any
non-targets which were detected" (§8.1.4): :meth:`PredictedIdentification.rename`,
:meth:`~PredictedIdentification.eliminate` and :meth:`~PredictedIdentification.confirm` return a
new frozen result and keep a log of the operator's edits for the record.

All positions are pixel ``(column, row)`` (Eq. 2.52-2.53); distances are in pixels.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from spg.errors import InputError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray, as_array
from spg.identify.epipolar import in_front

__all__ = [
    "Assignment",
    "AssignmentSource",
    "EditKind",
    "OperatorEdit",
    "PredictedIdentification",
    "Prediction",
    "identify_by_prediction",
    "predict_pixels",
]


def _readonly(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _check_ids(ids: Sequence[str], name: str) -> tuple[str, ...]:
    out = tuple(ids)
    for i in out:
        if not isinstance(i, str) or not i:
            raise InputError(f"target ids must be non-empty strings, got {i!r}", field=name)
    dup = sorted({i for i in out if out.count(i) > 1})
    if dup:
        raise InputError(f"duplicate target id {', '.join(dup)}", field=name)
    return out


@dataclass(frozen=True)
class Prediction:
    """Predicted pixel positions of the known targets visible from one camera station.

    Attributes
    ----------
    ids : tuple of str
        Ids of the targets predicted inside the image, in input order.
    pixel : (M, 2) ndarray of float64
        Their predicted positions, pixel ``(column, row)``.
    hidden : tuple of str
        Ids of the targets behind the camera or outside the raster (not predicted visible).
    """

    ids: tuple[str, ...]
    pixel: FloatArray
    hidden: tuple[str, ...]


def predict_pixels(
    camera: ProjectiveCamera,
    pixel: PixelGeometry,
    points_mm: ArrayLike,
    ids: Sequence[str],
    *,
    margin_px: float = 0.0,
) -> Prediction:
    """Project known targets into one camera's raster (§8.1.2: the circles on the live image).

    Parameters
    ----------
    camera : ProjectiveCamera
        The station's previous calibration or its nominal geometry.
    pixel : PixelGeometry
        The camera's raster (Eq. 2.52-2.53).
    points_mm : (N, 3) array_like
        Object coordinates of the known targets, mm.
    ids : sequence of str, length N
        Their ids.
    margin_px : float, optional
        Keep only predictions at least this far inside the image border, pixels.

    Returns
    -------
    Prediction
        The targets predicted visible (in front of the camera and inside the raster) and the rest.

    Raises
    ------
    InputError
        On duplicate or empty ids, a length mismatch or a negative margin.
    """
    X = as_array(points_mm, (None, 3), "points_mm")
    names = _check_ids(ids, "ids")
    if len(names) != len(X):
        raise InputError(f"{len(names)} ids for {len(X)} points", field="ids")
    if not np.isfinite(margin_px) or margin_px < 0:
        raise InputError(f"must be ≥ 0 pixels, got {margin_px}", field="margin_px")
    if len(X) == 0:
        return Prediction((), _readonly(np.empty((0, 2))), ())
    front = in_front(camera.projection_matrix, X)
    with np.errstate(divide="ignore", invalid="ignore"):
        img = camera.project(X)
    finite = np.isfinite(img).all(axis=1)
    px = np.full_like(img, np.nan)
    if finite.any():
        px[finite] = pixel.to_pixel(img[finite])
    visible = front & finite
    visible[visible] = pixel.contains(px[visible], margin=margin_px)
    return Prediction(
        ids=tuple(n for n, v in zip(names, visible, strict=True) if v),
        pixel=_readonly(px[visible]),
        hidden=tuple(n for n, v in zip(names, visible, strict=True) if not v),
    )


class AssignmentSource(enum.Enum):
    """Who named a detection."""

    PREDICTED = "predicted"  #: the automatic assignment to a predicted position
    OPERATOR = "operator"  #: the operator renamed it


class EditKind(enum.Enum):
    """Kinds of operator edit kept in :attr:`PredictedIdentification.edits`."""

    RENAME = "rename"
    ELIMINATE = "eliminate"
    CONFIRM = "confirm"


@dataclass(frozen=True)
class OperatorEdit:
    """One operator action on an identification (for the record)."""

    kind: EditKind
    detection: int | None = None
    target_id: str | None = None
    previous_id: str | None = None


@dataclass(frozen=True)
class Assignment:
    """A named detection.

    Attributes
    ----------
    detection : int
        Index of the detection in the detected-position array.
    target_id : str
        The target's id.
    distance_px : float
        Distance from the target's predicted position, pixels (NaN for an operator name of a target
        that had no prediction).
    runner_up_px : float
        Distance from the next-nearest *other* prediction, pixels (inf if none): a small margin
        ``runner_up_px − distance_px`` means the name deserves a second look.
    source : AssignmentSource
        Automatic or operator.
    """

    detection: int
    target_id: str
    distance_px: float
    runner_up_px: float
    source: AssignmentSource = AssignmentSource.PREDICTED


@dataclass(frozen=True)
class PredictedIdentification:
    """The naming of one image's detections, as proposed and then edited by the operator.

    Every detection is in exactly one of :attr:`assignments`, :attr:`unassigned` and
    :attr:`eliminated`.  Instances are immutable: the editing methods return new ones.

    Attributes
    ----------
    detected_px : (N, 2) ndarray
        The detected positions, pixel ``(column, row)``.
    predicted_px : (M, 2) ndarray
        The predicted positions, pixel.
    target_ids : tuple of str, length M
        Ids of the predictions.
    gate_px : float
        The distance gate used by the automatic assignment, pixels.
    assignments : tuple of Assignment
        Named detections, sorted by detection index.
    unassigned : tuple of int
        Detections without a name (non-targets until the operator names them).
    eliminated : tuple of int
        Detections the operator eliminated as non-targets.
    confirmed : bool
        Whether the operator has confirmed the naming as it stands.
    edits : tuple of OperatorEdit
        The operator's actions since the automatic assignment, in order.
    """

    detected_px: FloatArray
    predicted_px: FloatArray
    target_ids: tuple[str, ...]
    gate_px: float
    assignments: tuple[Assignment, ...]
    unassigned: tuple[int, ...]
    eliminated: tuple[int, ...] = ()
    confirmed: bool = False
    edits: tuple[OperatorEdit, ...] = field(default=())

    def __post_init__(self) -> None:
        n = len(self.detected_px)
        named = [a.detection for a in self.assignments]
        every = named + list(self.unassigned) + list(self.eliminated)
        if sorted(every) != list(range(n)):
            raise InputError(
                "each detection must be exactly once named, unassigned or eliminated",
                field="assignments",
            )
        ids = [a.target_id for a in self.assignments]
        if len(set(ids)) != len(ids):
            raise InputError("a target id is given to more than one detection", field="assignments")

    # --- views -------------------------------------------------------------------------------

    @property
    def n_detections(self) -> int:
        """Number of detections."""
        return len(self.detected_px)

    @property
    def missing(self) -> tuple[str, ...]:
        """Predicted targets that no detection is named after, in prediction order."""
        named = {a.target_id for a in self.assignments}
        return tuple(i for i in self.target_ids if i not in named)

    def names(self) -> dict[int, str]:
        """``{detection index: target id}`` of the named detections."""
        return {a.detection: a.target_id for a in self.assignments}

    def named_positions(self) -> tuple[tuple[str, ...], FloatArray]:
        """Ids and ``(K, 2)`` pixel positions of the named detections (for the calibration)."""
        ids = tuple(a.target_id for a in self.assignments)
        rows = [a.detection for a in self.assignments]
        return ids, self.detected_px[rows].copy()

    # --- operator edits (§8.1.4) ----------------------------------------------------------------

    def _check_detection(self, detection: int) -> int:
        if isinstance(detection, bool) or not isinstance(detection, int | np.integer):
            raise InputError(f"detection must be an index, got {detection!r}", field="detection")
        d = int(detection)
        if not 0 <= d < self.n_detections:
            raise InputError(f"no detection {d}: there are {self.n_detections}", field="detection")
        return d

    def rename(self, detection: int, target_id: str) -> PredictedIdentification:
        """Give ``detection`` the name ``target_id`` (an operator correction).

        The detection may have been named, unassigned or eliminated (renaming restores it).  If
        another detection carried ``target_id``, that one loses its name and is listed in
        :attr:`unassigned`, where the operator sees it.

        Parameters
        ----------
        detection : int
            Index of the detection.
        target_id : str
            The target's id; need not be among the predictions (a target the prediction missed).

        Returns
        -------
        PredictedIdentification
            A new, unconfirmed result.

        Raises
        ------
        InputError
            On an unknown detection index or an empty id.
        """
        d = self._check_detection(detection)
        if not isinstance(target_id, str) or not target_id:
            raise InputError(f"must be a non-empty id, got {target_id!r}", field="target_id")
        previous = self.names().get(d)
        kept = [a for a in self.assignments if a.detection != d and a.target_id != target_id]
        displaced = [a.detection for a in self.assignments if a.target_id == target_id]
        displaced = [x for x in displaced if x != d]
        distance, runner_up = _distances(
            self.detected_px[d], self.predicted_px, self.target_ids, target_id
        )
        new = Assignment(d, target_id, distance, runner_up, AssignmentSource.OPERATOR)
        assignments = tuple(sorted([*kept, new], key=lambda a: a.detection))
        unassigned = tuple(sorted({*self.unassigned, *displaced} - {d}))
        eliminated = tuple(x for x in self.eliminated if x != d)
        edit = OperatorEdit(EditKind.RENAME, d, target_id, previous)
        return replace(
            self,
            assignments=assignments,
            unassigned=unassigned,
            eliminated=eliminated,
            confirmed=False,
            edits=(*self.edits, edit),
        )

    def eliminate(self, detection: int) -> PredictedIdentification:
        """Eliminate ``detection`` as a non-target; a name it had becomes missing.

        Returns
        -------
        PredictedIdentification
            A new, unconfirmed result.

        Raises
        ------
        InputError
            On an unknown detection index or one already eliminated.
        """
        d = self._check_detection(detection)
        if d in self.eliminated:
            raise InputError(f"detection {d} is already eliminated", field="detection")
        previous = self.names().get(d)
        return replace(
            self,
            assignments=tuple(a for a in self.assignments if a.detection != d),
            unassigned=tuple(x for x in self.unassigned if x != d),
            eliminated=tuple(sorted([*self.eliminated, d])),
            confirmed=False,
            edits=(*self.edits, OperatorEdit(EditKind.ELIMINATE, d, None, previous)),
        )

    def confirm(self) -> PredictedIdentification:
        """The operator accepts the naming as it stands.

        Returns
        -------
        PredictedIdentification
            A new result with ``confirmed=True``.

        Raises
        ------
        InputError
            When no detection is named (there is nothing to confirm).
        """
        if not self.assignments:
            raise InputError("no detection is named: nothing to confirm", field="assignments")
        return replace(self, confirmed=True, edits=(*self.edits, OperatorEdit(EditKind.CONFIRM)))


def _distances(
    point: FloatArray, predicted: FloatArray, ids: tuple[str, ...], target_id: str
) -> tuple[float, float]:
    """Distance of ``point`` from ``target_id``'s prediction and from the nearest other one."""
    if len(predicted) == 0:
        return float("nan"), float("inf")
    d = np.hypot(*(predicted - point).T)
    own = ids.index(target_id) if target_id in ids else -1
    distance = float(d[own]) if own >= 0 else float("nan")
    others = np.delete(d, own) if own >= 0 else d
    return distance, float(others.min()) if len(others) else float("inf")


def identify_by_prediction(
    detected_px: ArrayLike,
    predicted_px: ArrayLike,
    target_ids: Sequence[str],
    *,
    gate_px: float = 8.0,
) -> PredictedIdentification:
    """Name detections by an optimal one-to-one assignment to predicted positions (§8.1.4).

    The assignment maximises the number of detection–prediction pairs closer than ``gate_px`` and,
    among those, minimises the sum of squared distances (``scipy.optimize.linear_sum_assignment``
    on the squared distances, with pairs outside the gate priced above any feasible total).  It is
    the global optimum, so two targets whose predictions are both near one detection cannot both
    take it, as a nearest-neighbour rule would allow.

    Parameters
    ----------
    detected_px : (N, 2) array_like
        Detected target centres, pixel ``(column, row)``.
    predicted_px : (M, 2) array_like
        Predicted positions of the known targets, pixel (e.g. :attr:`Prediction.pixel`).
    target_ids : sequence of str, length M
        Ids of the predictions.
    gate_px : float, optional
        Largest accepted distance between a detection and its prediction, pixels.  It must exceed
        the prediction error (a slightly moved camera, an old calibration) yet stay below half the
        smallest spacing of the predicted targets.

    Returns
    -------
    PredictedIdentification
        Named detections, unnamed detections and (as :attr:`~PredictedIdentification.missing`)
        predicted targets without a detection; unconfirmed.

    Raises
    ------
    InputError
        On a non-positive gate, duplicate ids or a length mismatch.
    """
    det = as_array(detected_px, (None, 2), "detected_px")
    pred = as_array(predicted_px, (None, 2), "predicted_px")
    ids = _check_ids(target_ids, "target_ids")
    if len(ids) != len(pred):
        raise InputError(f"{len(ids)} ids for {len(pred)} predictions", field="target_ids")
    if not np.isfinite(gate_px) or gate_px <= 0:
        raise InputError(f"must be a positive distance in pixels, got {gate_px}", field="gate_px")
    n, m = len(det), len(pred)
    assignments: list[Assignment] = []
    if n and m:
        D = np.hypot(det[:, None, 0] - pred[None, :, 0], det[:, None, 1] - pred[None, :, 1])
        inside = D <= gate_px
        # Any infeasible pair costs more than all feasible pairs together, so the solver first
        # maximises the number of gated pairs, then minimises their squared distances.
        big = gate_px**2 * (min(n, m) + 1)
        cost = np.where(inside, D**2, big)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if inside[r, c]:
                others = np.delete(D[r], c)
                runner = float(others.min()) if len(others) else float("inf")
                assignments.append(Assignment(int(r), ids[c], float(D[r, c]), runner))
    assignments.sort(key=lambda a: a.detection)
    named = {a.detection for a in assignments}
    return PredictedIdentification(
        detected_px=_readonly(det),
        predicted_px=_readonly(pred),
        target_ids=ids,
        gate_px=float(gate_px),
        assignments=tuple(assignments),
        unassigned=tuple(i for i in range(n) if i not in named),
    )
