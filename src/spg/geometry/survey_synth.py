"""Simulated theodolite surveys with known truth (§6.2), for tests and demonstrations.

Each station's horizontal circle gets a random zero; directions and zenith angles to the targets a
station can see are computed from the true positions, disturbed by Gaussian noise (a standard
deviation drawn per station from ``noise_arcsec``) and rounded to the instrument's resolution, as
the Wild T1000 of the thesis read to one second.  A target is visible when the station lies in
front of its face (``max_incidence`` from the face normal).  Every station also sights the next
station of the list, which orients its circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from spg.geometry.survey import ARCSEC, Station, TheodoliteObservations
from spg.geometry.validate import FloatArray, as_array

__all__ = ["ring_of_stations", "simulate_survey"]


def ring_of_stations(
    centre: ArrayLike, radius: float, n: int, heights: ArrayLike, *, start: float = 0.0
) -> list[Station]:
    """``n`` stations on a horizontal circle around ``centre`` (mm), Y up.

    Parameters
    ----------
    centre : (3,) array_like
        Centre of the ring; its Y is ignored.
    radius : float
        Ring radius, mm.
    n : int
        Number of stations.
    heights : (n,) array_like
        Instrument heights (Y), mm.
    start : float, optional
        Azimuth of the first station from +Z towards +X, radians.
    """
    c = as_array(centre, (3,), "centre")
    h = as_array(heights, (n,), "heights")
    out = []
    for k in range(n):
        az = start + 2 * math.pi * k / n
        out.append(
            Station(
                f"S{k + 1}",
                np.array([c[0] + radius * math.sin(az), h[k], c[2] + radius * math.cos(az)]),
            )
        )
    return out


def simulate_survey(
    names: Sequence[str],
    targets: ArrayLike,
    stations: Sequence[Station],
    rng: np.random.Generator,
    *,
    normals: ArrayLike | None = None,
    noise_arcsec: tuple[float, float] = (1.0, 3.0),
    resolution_arcsec: float = 1.0,
    max_incidence: float = math.radians(70.0),
) -> TheodoliteObservations:
    """Theodolite observations of ``targets`` from ``stations`` (see the module notes).

    Parameters
    ----------
    names : sequence of str
        Target names.
    targets : (T, 3) array_like
        True target positions, mm.
    stations : sequence of Station
    rng : numpy.random.Generator
    normals : (T, 3) array_like, optional
        Outward normals of the targets' faces; every target is visible from everywhere if omitted.
    noise_arcsec : (float, float)
        Range of the per-station standard deviation of the angle noise, seconds of arc.
    resolution_arcsec : float
        Rounding of the readings, seconds of arc (0: no rounding).
    max_incidence : float
        Largest angle between a face normal and the sight line, radians.

    Returns
    -------
    TheodoliteObservations
        Zenith angles.
    """
    X = as_array(targets, (len(names), 3), "targets")
    nrm = None if normals is None else as_array(normals, (len(names), 3), "normals")
    st, tg, hz, zen = [], [], [], []
    step = resolution_arcsec * ARCSEC

    def reading(angle: FloatArray, sigma: float) -> FloatArray:
        noisy = angle + rng.normal(0.0, sigma * ARCSEC, np.shape(angle))
        return np.round(noisy / step) * step if step > 0 else noisy

    for k, s in enumerate(stations):
        zero = rng.uniform(0.0, 2 * math.pi)
        sigma = rng.uniform(*noise_arcsec)
        d = X - s.position
        dist = np.linalg.norm(d, axis=1)
        u = d / dist[:, None]
        visible = np.ones(len(names), dtype=bool)
        if nrm is not None:
            visible = np.einsum("ij,ij->i", -u, nrm / np.linalg.norm(nrm, axis=1)[:, None]) >= (
                math.cos(max_incidence)
            )
        other = stations[(k + 1) % len(stations)]
        sight_names = [names[int(i)] for i in np.flatnonzero(visible)] + [other.name]
        sight = np.vstack([u[visible], (other.position - s.position)[None, :]])
        sight /= np.linalg.norm(sight, axis=1, keepdims=True)
        h = np.mod(np.arctan2(sight[:, 2], sight[:, 0]) - zero, 2 * math.pi)
        z = np.arccos(np.clip(sight[:, 1], -1.0, 1.0))
        st += [s.name] * len(sight_names)
        tg += sight_names
        hz.append(np.mod(reading(h, sigma), 2 * math.pi))
        zen.append(reading(z, sigma))
    return TheodoliteObservations(st, tg, np.concatenate(hz), np.concatenate(zen))
