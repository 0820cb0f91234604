"""Bookkeeping of a bundle adjustment: which parameters are unknowns and where they live.

A :class:`Layout` is built once from a :class:`~spg.geometry.bundle.problem.BundleProblem` whose
provisional values are complete.  It numbers the free camera-side parameters (interior, camera by
camera, then exterior, image by image), sorts the observations by point (so that the
observations of a point are contiguous, which the partitioned solution needs), sets the weights
and checks the structural conditions of §2.2 that can be checked before any arithmetic: every
point on at least two rays unless it is control in all three coordinates, enough observations per
image, no unknown without observations and a non-negative redundancy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.bundle.model import (
    EXTERIOR_NAMES,
    INTERIOR_NAMES,
    N_INTERIOR,
    AdditionalParameters,
    continuous_angles,
    rotations_and_axes,
)
from spg.geometry.bundle.normals import ReductionPlan, reduction_plan
from spg.geometry.bundle.problem import BundleOptions, BundleProblem
from spg.geometry.rotation import angles_from_matrix, matrix_from_angles, matrix_from_axis_angle
from spg.geometry.validate import FloatArray

__all__ = ["Layout", "State"]


@dataclass
class State:
    """Current values of all parameters (fixed ones included).

    Attributes
    ----------
    interior : (n_cameras, P) ndarray
        :data:`~spg.geometry.bundle.model.INTERIOR_NAMES` rows.
    exterior : (n_images, 6) ndarray
        ``Xc, Yc, Zc, ω, κ, φ`` rows (mm, radians).
    points : (M, 3) ndarray
        Coordinates of the adjusted (observed) points, mm.
    """

    interior: FloatArray
    exterior: FloatArray
    points: FloatArray

    def copy(self) -> State:
        """A deep copy."""
        return State(self.interior.copy(), self.exterior.copy(), self.points.copy())


def _names(items: list[str], limit: int = 5) -> str:
    more = len(items) - limit
    return ", ".join(items[:limit]) + (f" and {more} more" if more > 0 else "")


class Layout:
    """The unknowns, weights and observation order of one adjustment.

    Parameters
    ----------
    problem : BundleProblem
        With complete provisional values (every image oriented, every point coordinated).
    options : BundleOptions

    Raises
    ------
    DegenerateGeometry
        When a structural condition of §2.2 fails; the message names the images or points.
    """

    def __init__(self, problem: BundleProblem, options: BundleOptions) -> None:
        self.problem = problem
        obs = problem.observations
        pts = problem.points
        ext = problem.exterior_rows()
        if np.any(np.isnan(ext)):
            raise InputError("internal: provisional exterior orientations are incomplete")
        self.cam_of_image = problem.camera_index
        n_img, n_cam = len(problem.images), len(problem.cameras)

        # --- points that take part: the observed ones -------------------------------------
        rays = np.bincount(obs.point, minlength=len(pts))
        unobserved = np.flatnonzero((rays == 0) & ~np.all(pts.fixed, axis=1))
        if unobserved.size:
            raise DegenerateGeometry(
                "point(s) "
                + _names([pts.names[i] for i in unobserved])
                + " are not observed in any image: remove them or fix their coordinates"
            )
        self.active = np.flatnonzero(rays > 0)  # problem point index of each solver point
        if np.any(np.isnan(pts.xyz[self.active])):
            raise InputError("internal: provisional point coordinates are incomplete")
        to_active = np.full(len(pts), -1, dtype=np.int64)
        to_active[self.active] = np.arange(self.active.size)
        constrained = pts.fixed | np.isfinite(pts.std)
        lonely = np.flatnonzero((rays == 1) & ~np.all(constrained, axis=1))
        if lonely.size:
            raise DegenerateGeometry(
                "point(s) "
                + _names([pts.names[i] for i in lonely])
                + " are seen in only one image: a point needs at least two rays (§2.2 (i)) "
                "unless all three of its coordinates are control"
            )

        # --- observation order: by point ---------------------------------------------------
        order = np.argsort(to_active[obs.point], kind="stable")
        self.order = order  # solver observation k is problem observation order[k]
        self.obs_point = to_active[obs.point][order]
        self.obs_image = obs.image[order]
        self.obs_camera = self.cam_of_image[self.obs_image]
        self.xy = obs.xy[order]
        std = obs.std[order]
        std = np.where(np.isfinite(std), std, options.image_std)
        self.sqrt_w = options.image_std / std  # (n, 2): √p with p = σ0²/σ²
        counts = np.bincount(self.obs_point, minlength=self.active.size)
        self.ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

        # --- camera-side unknowns ----------------------------------------------------------
        image_obs = np.bincount(obs.image, minlength=n_img)
        camera_obs = np.bincount(self.cam_of_image, weights=image_obs, minlength=n_cam)
        self.int_index = np.full((n_cam, N_INTERIOR), -1, dtype=np.int64)
        self.ext_index = np.full((n_img, 6), -1, dtype=np.int64)
        names: list[str] = []
        prior_idx: list[int] = []
        prior_val: list[float] = []
        prior_w: list[float] = []
        unobserved_cams = []
        for ci, cam in enumerate(problem.cameras):
            free = [n for n in cam.names if n not in cam.fixed]
            if free and camera_obs[ci] == 0:
                unobserved_cams.append(cam.name)
                continue
            for n in free:
                j = INTERIOR_NAMES.index(n)
                self.int_index[ci, j] = len(names)
                if n in cam.std:
                    prior_idx.append(len(names))
                    prior_val.append(float(cam.values.get(n, 0.0)))
                    prior_w.append((options.image_std / cam.std[n]) ** 2)
                names.append(f"camera {cam.name} {n}")
        if unobserved_cams:
            raise DegenerateGeometry(
                "camera(s) " + _names(unobserved_cams) + " have free interior parameters but no "
                "observations in their images"
            )
        short = []
        # Images whose three angles are all free and unweighted are rotated incrementally about
        # their own camera axes (R ← exp([δ]×)·R) instead of through ω, κ, φ: the same
        # unknowns, but free of the ω-κ-φ singularity at κ = ±90° (a camera whose x' axis is
        # parallel to object Z, e.g. a horizontal view along X).
        angles = set(EXTERIOR_NAMES[3:])
        self.local_rotation = np.array(
            [not (angles & (set(im.fixed) | set(im.std))) for im in problem.images], dtype=bool
        )
        for j, im in enumerate(problem.images):
            free = [n for n in EXTERIOR_NAMES if n not in im.fixed]
            if free and 2 * image_obs[j] < len(free):
                short.append(f"{im.name} ({image_obs[j]} observations, {len(free)} unknowns)")
            for k, n in enumerate(EXTERIOR_NAMES):
                if n in im.fixed:
                    continue
                self.ext_index[j, k] = len(names)
                if n in im.std:
                    prior_idx.append(len(names))
                    prior_val.append(float(ext[j, k]))
                    prior_w.append((options.image_std / im.std[n]) ** 2)
                if self.local_rotation[j] and k >= 3:
                    names.append(f"image {im.name} rotation about {'xyz'[k - 3]}'")
                else:
                    names.append(f"image {im.name} {n}")
        if short:
            raise DegenerateGeometry(
                "image(s) " + _names(short) + " have too few observations for their exterior "
                "orientation (§2.2 (ii): at least five well-placed points)"
            )
        self.camera_names = tuple(names)
        self.n_camera = len(names)
        self.prior_idx = np.array(prior_idx, dtype=np.int64)
        self.prior_val = np.array(prior_val)
        self.prior_w = np.array(prior_w)

        # --- local columns of each observation: 6 exterior + the camera's free interior ----
        n_free_int = (self.int_index >= 0).sum(axis=1)
        self.k_int = int(n_free_int.max()) if n_cam else 0
        sel = np.full((n_cam, self.k_int), N_INTERIOR, dtype=np.int64)  # pad: a zero column
        gint = np.full((n_cam, self.k_int), self.n_camera, dtype=np.int64)  # pad: discarded
        for ci in range(n_cam):
            cols = np.flatnonzero(self.int_index[ci] >= 0)
            sel[ci, : cols.size] = cols
            gint[ci, : cols.size] = self.int_index[ci, cols]
        self.int_select = sel
        # Lens models with free coefficients: only their derivatives are computed.
        self.lens = frozenset(
            cam.model
            for ci, cam in enumerate(problem.cameras)
            if cam.model is not AdditionalParameters.NONE
            and any(self.int_index[ci, INTERIOR_NAMES.index(n)] >= 0 for n in cam.names[3:])
        )
        gext = np.where(self.ext_index >= 0, self.ext_index, self.n_camera)
        self.G = np.concatenate([gext[self.obs_image], gint[self.obs_camera]], axis=1)
        # Camera-side rows of each image's observations (the same for all of them).
        self.image_G = np.concatenate([gext, gint[self.cam_of_image]], axis=1)
        self._image_order: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._plan: ReductionPlan | None = None

        # --- point control -------------------------------------------------------------------
        act = self.active
        self.point_fixed = pts.fixed[act]
        sd = pts.std[act]
        self.point_weighted = np.isfinite(sd)
        self.point_prior = pts.xyz[act]
        self.point_w = np.where(self.point_weighted, (options.image_std / sd) ** 2, 0.0)

        # --- redundancy ------------------------------------------------------------------------
        n_point_unknowns = int((~self.point_fixed).sum())
        self.n_unknowns = self.n_camera + n_point_unknowns
        self.n_observations = 2 * len(order) + self.prior_idx.size + int(self.point_weighted.sum())
        self.dof = self.n_observations - self.n_unknowns
        if self.dof < 0:
            raise DegenerateGeometry(
                f"{self.n_observations} observations cannot determine {self.n_unknowns} "
                "unknowns (§2.2 (iv))"
            )

    def image_order(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(by_image, bounds, image_G)``: the observations sorted by image, where each image's
        run begins (``K + 1``), and the camera-side rows of each image ``(K, k)``.
        """
        if self._image_order is None:
            by_image = np.argsort(self.obs_image, kind="stable")
            counts = np.bincount(self.obs_image, minlength=len(self.image_G))
            bounds = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            self._image_order = (by_image, bounds, self.image_G)
        return self._image_order

    def plan(self) -> ReductionPlan:
        """How the reduced matrix is accumulated (:func:`.normals.reduction_plan`)."""
        if self._plan is None:
            self._plan = reduction_plan(self.ptr, self.G, self.obs_image, self.n_camera)
        return self._plan

    def initial_state(self) -> State:
        """The provisional values."""
        p = self.problem
        return State(
            p.interior_rows(), p.exterior_rows(), np.array(p.points.xyz[self.active], copy=True)
        )

    def apply(self, state: State, dc: FloatArray, dp: FloatArray) -> State:
        """``state`` corrected by camera-side ``dc`` and point ``dp`` (fixed values kept)."""
        new = state.copy()
        mi = self.int_index >= 0
        new.interior[mi] += dc[self.int_index[mi]]
        me = self.ext_index >= 0
        me[self.local_rotation, 3:] = False
        new.exterior[me] += dc[self.ext_index[me]]
        for j in np.flatnonzero(self.local_rotation):
            delta = dc[self.ext_index[j, 3:]]
            R = matrix_from_axis_angle(delta) @ matrix_from_angles(*state.exterior[j, 3:])
            new.exterior[j, 3:] = continuous_angles(angles_from_matrix(R), state.exterior[j, 3:])
        new.points += np.where(self.point_fixed, 0.0, dp)
        return new

    def angle_jacobian(self, state: State, j: int) -> FloatArray:
        """``∂(ω, κ, φ)/∂(unknowns)`` of image ``j``'s rotation (identity for ω-κ-φ unknowns).

        For an incrementally rotated image, ``Σ dθ·a_θ = δ`` (see
        :func:`~spg.geometry.bundle.model.rotations_and_axes`), so the Jacobian is ``A⁻¹`` with
        the axes ``a_θ`` as columns; it is infinite at κ = ±90°, where ω and φ are not separable.
        """
        if not self.local_rotation[j]:
            return np.eye(3)
        _, axes = rotations_and_axes(state.exterior[j : j + 1])
        with np.errstate(all="ignore"):
            try:
                return np.linalg.inv(axes[0].T)
            except np.linalg.LinAlgError:
                return np.full((3, 3), np.inf)

    def camera_values(self, state: State) -> FloatArray:
        """The current values of the camera-side unknowns, in their order."""
        out = np.empty(self.n_camera)
        mi = self.int_index >= 0
        out[self.int_index[mi]] = state.interior[mi]
        me = self.ext_index >= 0
        out[self.ext_index[me]] = state.exterior[me]
        return out
