"""Newton's method for the inverse of an image correction, point by point (Eq. 2.45-2.47).

The lens models give the *corrected* coordinates of an observed point; projecting an object
point needs the inverse, the observed point whose corrected value is a given ideal one.  Each
point is a 2 × 2 Newton problem; all points are iterated together.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from spg.errors import ConvergenceError
from spg.geometry.validate import FloatArray

__all__ = ["invert_corrections"]


def invert_corrections(
    start: FloatArray,
    residual_and_jacobian: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
    *,
    tol: float,
    max_iter: int,
    failure: str,
) -> FloatArray:
    """Solve ``f(xy) = 0`` for every point by Newton's method.

    Parameters
    ----------
    start : (N, 2) ndarray
        Starting points, mm.
    residual_and_jacobian : callable
        ``xy ↦ (f, J)``: the ``(N, 2)`` residual (corrected − ideal, mm) and its ``(N, 2, 2)``
        derivative with respect to ``xy``.
    tol : float
        Convergence when the largest step is below ``tol`` mm.
    max_iter : int
        Most Newton steps.
    failure : str
        The message of the error when it does not converge.

    Returns
    -------
    (N, 2) ndarray
        The solution, mm.

    Raises
    ------
    ConvergenceError
        With ``failure`` when a step is singular or not finite (the corrections fold the image
        over) or ``tol`` is not reached in ``max_iter`` steps.
    """
    xy = start
    for _ in range(max_iter):
        f, J = residual_and_jacobian(xy)
        with np.errstate(all="ignore"):
            try:
                step = np.linalg.solve(J, f[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:  # the corrections fold the image over
                break
        if not np.all(np.isfinite(step)):
            break
        xy = xy - step
        if np.max(np.abs(step), initial=0.0) < tol:
            return xy
    raise ConvergenceError(failure)
