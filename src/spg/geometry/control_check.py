"""The calibration and system check: intersected points against their surveyed coordinates
(§8.1.5, §8.3, §9.1, Fig. 9.4).

The intersection itself is :func:`spg.geometry.intersection.intersect`; this module compares
its points with the survey.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.validate import FloatArray, as_array

__all__ = ["ControlCheck", "check_against_control"]


@dataclass(frozen=True)
class ControlCheck:
    """Intersected points compared with their surveyed coordinates (§8.1.5, §8.3, Fig. 9.4).

    Attributes
    ----------
    discrepancies : (N, 3) ndarray of float64
        ``computed − surveyed`` (dX, dY, dZ), mm: where the intersection put each target
        relative to its survey, the one convention of every SPG check and record.
    vector : (N,) ndarray of float64
        Lengths of the discrepancy vectors, mm.
    rmse : (3,) ndarray of float64
        Root mean square of dX, dY, dZ, mm.
    rmse_vector : float
        Root mean square vector length ``sqrt(mean |d|²)``, mm (Fig. 9.4's last column).
    """

    discrepancies: FloatArray
    vector: FloatArray
    rmse: FloatArray
    rmse_vector: float


def check_against_control(computed: ArrayLike, surveyed: ArrayLike) -> ControlCheck:
    """The calibration / system check: intersected minus surveyed coordinates (Fig. 9.4).

    One sign convention everywhere in SPG (``spg intersect --check``, the workflow's calibration
    and system checks, the records): discrepancy = intersected − surveyed.

    Parameters
    ----------
    computed : (N, 3) array_like
        Intersected coordinates, mm (N ≥ 1).
    surveyed : (N, 3) array_like
        The same targets' surveyed coordinates, mm.

    Returns
    -------
    ControlCheck
    """
    c = as_array(computed, (None, 3), "computed")
    if c.shape[0] == 0:
        raise InputError("no intersected target to compare with the control", field="computed")
    d = c - as_array(surveyed, (c.shape[0], 3), "surveyed")
    vector = np.sqrt(np.einsum("ij,ij->i", d, d))
    rmse = np.sqrt(np.mean(d * d, axis=0))
    for a in (d, vector, rmse):
        a.setflags(write=False)
    return ControlCheck(d, vector, rmse, float(np.sqrt(np.mean(vector * vector))))
