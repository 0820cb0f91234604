"""Each monitoring window's mass against its baseline: a reflection or a partial occlusion in one
camera (issue 13).

The centring already sums every window's weights, ``S0 = Σ max(g − t, 0)`` (§4.3.1; the first
column of :attr:`spg.imaging.window_centring.WindowCentring.sums`).  A target that moves within
its window keeps its mass: a breathing or still patient changes ``S0`` by the sensor noise and
the thresholding of the target's edge pixels (about 3 % in the synthetic scene, up to 10 % for
the dimmest window of the thesis cameras).  A saturated reflection touching the target adds the
part of the spot that lies off the target — half its area or more when it sits on the rim, +50 %
to +400 % of the window's mass in the simulated rooms — and a partial occlusion removes mass.
The centroid shift such a spot causes can stay within the ray-consistency gate: a target seen by
two cameras has a single residual degree of freedom, along the epipolar line, and a spot that
pulls the centroid along it is absorbed into the 3-D displacement (below the tolerance).  The
mass is not: it names the disturbed camera too, where the residual of a two-ray target cannot
tell which of the two cameras moved.

:class:`WindowMass` keeps, per ray, the mean ``S0`` over the first healthy frames of monitoring
and its noise, and gates the change from that mean at ``max(gate_sigma · σ̂, floor · mean)``.
Nothing is allocated per frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError

__all__ = ["WindowMass"]


class WindowMass:
    """Each checked window's zeroth moment compared with its own baseline.

    Parameters
    ----------
    checked : (R,) array_like of bool
        Which rays (the centring's moment order) are checked: those of the monitored targets.
    baseline_frames : int
        Frames in the baseline (≥ 2); the same healthy frames as the ray-consistency baseline.
    gate_sigma : float
        The gate in units of each window's mass noise ``σ̂`` (the standard deviation of ``S0``
        over the baseline).
    floor : float
        The gate's floor as a fraction of the window's baseline mass (0.25: a change of a
        quarter of its mass).

    Attributes
    ----------
    mean : (R,) ndarray
        After the baseline: each window's mean ``S0``.
    sigma : (R,) ndarray
        After the baseline: each window's ``σ̂`` of ``S0``.
    gate : (R,) ndarray
        After the baseline: each window's gate (∞ for a ray not checked).
    """

    def __init__(
        self,
        checked: NDArray[np.bool_],
        baseline_frames: int,
        gate_sigma: float,
        floor: float,
    ) -> None:
        if int(baseline_frames) != baseline_frames or baseline_frames < 2:
            raise InputError(f"must be an integer ≥ 2, got {baseline_frames}", field="frames")
        for name, value in (("gate_sigma", gate_sigma), ("floor", floor)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"must be positive, got {value}", field=name)
        self._checked = np.asarray(checked, dtype=bool).copy()
        (R,) = self._checked.shape
        self.baseline_frames = int(baseline_frames)
        self.gate_sigma = float(gate_sigma)
        self.floor = float(floor)
        self._samples = np.zeros((self.baseline_frames, R))
        self.count = 0
        self.mean = np.zeros(R)
        self.sigma = np.zeros(R)
        self.gate = np.full(R, math.inf)
        self._inv_gate = np.zeros(R)
        self._d = np.empty(R)
        self.ready = False

    def add(self, s0: NDArray[np.float64]) -> bool:
        """Add one healthy frame's ``(R,)`` window masses to the baseline; True once complete."""
        self._samples[self.count] = s0
        self.count += 1
        if self.count == self.baseline_frames:
            samples = self._samples
            self.mean = samples.mean(axis=0)
            self.sigma = samples.std(axis=0, ddof=1)
            gate = np.maximum(self.gate_sigma * self.sigma, self.floor * self.mean)
            ok = self._checked & (gate > 0.0)
            self.gate = np.where(ok, gate, math.inf)
            self._inv_gate = np.where(ok, 1.0 / np.where(ok, gate, 1.0), 0.0)
            self.ready = True
        return self.ready

    def consistent(self, s0: NDArray[np.float64]) -> bool:
        """True when every checked window's mass is within its gate of its baseline (the hot
        path).  The per-ray score ``|S0 − mean| / gate`` stays in :attr:`score`.
        """
        d = self._d
        np.subtract(s0, self.mean, out=d)
        np.multiply(d, self._inv_gate, out=d)
        np.abs(d, out=d)
        return bool(np.maximum.reduce(d) <= 1.0)

    @property
    def score(self) -> NDArray[np.float64]:
        """``(R,)`` after :meth:`consistent`: ``|change| / gate`` per ray (0 for unchecked)."""
        return self._d

    def worst(self, s0: NDArray[np.float64]) -> tuple[int, float, float]:
        """After :meth:`consistent`: ``(ray, relative change, relative gate)`` of the worst
        window; the change is ``S0 / mean − 1`` (signed), the gate ``gate / mean``.
        """
        ray = int(np.argmax(self._d))
        mean = float(self.mean[ray])
        return ray, float(s0[ray]) / mean - 1.0, float(self.gate[ray]) / mean
