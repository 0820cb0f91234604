"""Synthetic bundle networks with known truth, for tests and benchmarks.

A cloud of object points inside a cube is photographed by convergent images on a ring around it
(:func:`synthetic_network`; :func:`synthetic_bal` does the same with BAL cameras);
the observations are the exact projections (additional parameters applied, Eq. 2.48-2.49) plus
optional Gaussian noise, and the provisional values are the truth plus random perturbations.  The
random generator is passed in, so every network is reproducible.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from spg.geometry.bundle.bal import BALProblem, project
from spg.geometry.bundle.model import (
    INTERIOR_NAMES,
    AdditionalParameters,
    interior_names,
    observed_from_ideal,
    rotations_and_axes,
)
from spg.geometry.bundle.problem import (
    BundleCamera,
    BundleImage,
    BundleProblem,
    ObservationSet,
    PointSet,
)
from spg.geometry.camera import Exterior
from spg.geometry.rotation import axis_angle_from_matrix
from spg.geometry.validate import FloatArray

__all__ = ["SyntheticBAL", "SyntheticNetwork", "synthetic_bal", "synthetic_network"]


@dataclass(frozen=True)
class SyntheticNetwork:
    """A bundle problem and the truth it was made from.

    Attributes
    ----------
    problem : BundleProblem
        Provisional values = truth + perturbations.
    points : (M, 3) ndarray
        True object coordinates, mm.
    exterior : (K, 6) ndarray
        True ``Xc, Yc, Zc, ω, κ, φ`` per image.
    interior : (P,) ndarray
        True interior row (:data:`~spg.geometry.bundle.model.INTERIOR_NAMES`).
    noise : float
        Standard deviation of the added image noise, mm.
    """

    problem: BundleProblem
    points: FloatArray
    exterior: FloatArray
    interior: FloatArray
    noise: float


def synthetic_network(
    rng: np.random.Generator,
    *,
    n_points: int = 40,
    n_images: int = 6,
    extent: float = 600.0,
    distance: float = 3000.0,
    c: float = -25.0,
    model: AdditionalParameters = AdditionalParameters.NONE,
    affinity: bool = False,
    truth: Mapping[str, float] | None = None,
    free_interior: tuple[str, ...] = (),
    noise: float = 0.0,
    visibility: float = 1.0,
    n_control: int = 4,
    perturb: tuple[float, float, float] = (2.0, 20.0, 0.01),
    rolls: bool = True,
) -> SyntheticNetwork:
    """Make a convergent network of ``n_images`` around ``n_points`` (see the module notes).

    Parameters
    ----------
    rng : numpy.random.Generator
    n_points, n_images : int
    extent : float
        Side of the cube holding the points, mm.
    distance : float
        Distance of the perspective centres from the cube's centre, mm.
    c : float
        Principal distance (negative), mm.
    model : AdditionalParameters
        Lens corrections of the camera.
    affinity : bool
        Whether the camera carries affinity and shear.
    truth : mapping, optional
        True values of interior parameters other than ``c`` (xp, yp, k1, …).
    free_interior : tuple of str
        Interior parameters left free (the others are fixed at their true values).
    noise : float
        Standard deviation of the image noise, mm.
    visibility : float
        Probability that an image sees a point (every point keeps at least two images).
    n_control : int
        The first ``n_control`` points are fixed control (all three coordinates).
    perturb : (float, float, float)
        Standard deviations of the provisional errors of points (mm), centres (mm) and angles
        (radians).
    rolls : bool
        Rotate the images about their axes by random multiples of 90° (kappa-like rolls).

    Returns
    -------
    SyntheticNetwork
    """
    pts = rng.uniform(-extent / 2, extent / 2, (n_points, 3))
    interior = np.zeros(len(INTERIOR_NAMES))
    interior[0] = c
    for name, value in (truth or {}).items():
        interior[INTERIOR_NAMES.index(name)] = value
    exteriors = []
    for j in range(n_images):
        az = 2 * np.pi * j / n_images
        el = np.radians(25.0 + 15.0 * np.sin(3 * az))
        centre = distance * np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
        up = np.array([0.0, 1.0, 0.0])
        if rolls and j % 2:
            up = np.array([np.cos(az), 0.0, -np.sin(az)])  # a 90° roll
        e = Exterior.look_at(centre, rng.normal(0, extent / 20, 3), up)
        exteriors.append([e.Xc, e.Yc, e.Zc, e.omega, e.kappa, e.phi])
    ext = np.array(exteriors)
    seen = rng.random((n_images, n_points)) < visibility
    for i in np.flatnonzero(seen.sum(axis=0) < 2):
        seen[rng.choice(n_images, 2, replace=False), i] = True
    img_idx, pt_idx = np.nonzero(seen)
    R, _ = rotations_and_axes(ext)
    q = np.einsum("nij,nj->ni", R[img_idx], pts[pt_idx] - ext[img_idx, :3])
    ideal = c * q[:, :2] / q[:, 2:3]
    rows = np.repeat(interior[None, :], img_idx.size, axis=0)
    xy = observed_from_ideal(ideal, rows)
    if noise > 0:
        xy = xy + rng.normal(0.0, noise, xy.shape)
    names = interior_names(model, affinity)
    values = {n: float(interior[INTERIOR_NAMES.index(n)]) for n in names}
    camera = BundleCamera(
        "cam", values, model, affinity, fixed=frozenset(n for n in names if n not in free_interior)
    )
    p_pts, p_centre, p_angle = perturb
    prov_ext = ext.copy()
    prov_ext[:, :3] += rng.normal(0, p_centre, (n_images, 3))
    prov_ext[:, 3:] += rng.normal(0, p_angle, (n_images, 3))
    images = tuple(
        BundleImage(f"img{j + 1}", "cam", Exterior(*prov_ext[j])) for j in range(n_images)
    )
    fixed = np.zeros((n_points, 3), dtype=bool)
    fixed[:n_control] = True
    prov_pts = pts + np.where(fixed, 0.0, rng.normal(0, p_pts, pts.shape))
    points = PointSet([f"P{i + 1}" for i in range(n_points)], prov_pts, fixed)
    problem = BundleProblem((camera,), images, points, ObservationSet(img_idx, pt_idx, xy))
    return SyntheticNetwork(problem, pts, ext, interior, noise)


@dataclass(frozen=True)
class SyntheticBAL:
    """A BAL problem (start values = truth + perturbations) and the truth it was made from."""

    problem: BALProblem
    cameras: FloatArray
    points: FloatArray


def synthetic_bal(
    rng: np.random.Generator,
    *,
    n_cameras: int = 6,
    n_points: int = 60,
    visibility: float = 0.7,
    noise: float = 0.0,
    perturb: tuple[float, float, float] = (0.02, 0.02, 0.01),
) -> SyntheticBAL:
    """A ring of BAL cameras (:mod:`spg.geometry.bundle.bal`) around a cloud of points.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_cameras, n_points : int
    visibility : float
        Probability that a camera sees a point (every point keeps at least two cameras).
    noise : float
        Standard deviation of the image noise, pixels.
    perturb : (float, float, float)
        Relative standard deviations of the start values: points and translations (of the
        cloud's size), rotations (radians) and the focal length (of itself); ``k1``, ``k2``
        start at zero.

    Returns
    -------
    SyntheticBAL
    """
    pts = rng.uniform(-1.0, 1.0, (n_points, 3))
    cams = np.empty((n_cameras, 9))
    for j in range(n_cameras):
        az = 2 * np.pi * j / n_cameras
        centre = 6.0 * np.array([np.sin(az), 0.3 * np.cos(3 * az), np.cos(az)])
        z_axis = centre / np.linalg.norm(centre)  # a BAL camera looks down its −z axis
        x_axis = np.cross([0.0, 1.0, 0.0], z_axis)
        x_axis /= np.linalg.norm(x_axis)
        R = np.vstack([x_axis, np.cross(z_axis, x_axis), z_axis])
        cams[j, :3] = axis_angle_from_matrix(R)
        cams[j, 3:6] = -R @ centre
        cams[j, 6] = rng.uniform(500.0, 900.0)
        cams[j, 7] = rng.normal(0.0, 0.05)
        cams[j, 8] = rng.normal(0.0, 0.01)
    seen = rng.random((n_cameras, n_points)) < visibility
    for i in np.flatnonzero(seen.sum(axis=0) < 2):
        seen[rng.choice(n_cameras, 2, replace=False), i] = True
    cam_idx, pt_idx = np.nonzero(seen)
    xy = project(cams, pts, cam_idx, pt_idx, jacobian=False).pixel
    if noise > 0:
        xy = xy + rng.normal(0.0, noise, xy.shape)
    p_pts, p_rot, p_f = perturb
    start_c = cams.copy()
    start_c[:, :3] += rng.normal(0.0, p_rot, (n_cameras, 3))
    start_c[:, 3:6] += rng.normal(0.0, p_pts, (n_cameras, 3))
    start_c[:, 6] *= 1.0 + rng.normal(0.0, p_f, n_cameras)
    start_c[:, 7:] = 0.0
    start_p = pts + rng.normal(0.0, p_pts, pts.shape)
    problem = BALProblem(cam_idx, pt_idx, xy, start_c, start_p)
    return SyntheticBAL(problem, cams, pts)
