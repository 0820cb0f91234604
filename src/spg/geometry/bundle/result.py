"""Results of a bundle adjustment: adjusted values, precision, residuals and data snooping."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import InputError
from spg.geometry.bundle.model import AdditionalParameters
from spg.geometry.bundle.problem import BundleProblem
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.validate import FloatArray

__all__ = [
    "BundleResult",
    "CameraEstimate",
    "ImageEstimate",
    "ObservationSuspect",
    "PointEstimates",
]


@dataclass(frozen=True)
class CameraEstimate:
    """Adjusted interior orientation of one camera.

    Attributes
    ----------
    name : str
    model : AdditionalParameters
    affinity : bool
    values : dict of str to float
        Every parameter the camera carries (mm; k1 mm⁻², k2 mm⁻⁴, k3 mm⁻⁶, p1 p2 mm⁻¹, …).
    std : dict of str to float
        Standard deviations (0 for fixed parameters; NaN when not computed).
    free : tuple of str
        The parameters that were unknowns, in the order of ``correlation``.
    correlation : (k, k) ndarray
        Correlation matrix of the free parameters.
    """

    name: str
    model: AdditionalParameters
    affinity: bool
    values: dict[str, float]
    std: dict[str, float]
    free: tuple[str, ...]
    correlation: FloatArray


@dataclass(frozen=True)
class ImageEstimate:
    """Adjusted exterior orientation of one image.

    Attributes
    ----------
    name, camera : str
    exterior : Exterior
        ``Xc, Yc, Zc`` (mm) and ``ω, κ, φ`` (radians).
    std : dict of str to float
        Standard deviations of ``Xc … phi`` (mm, radians; 0 for fixed).
    correlation_names : tuple of str
        The unknowns of ``correlation``: the image's free exterior parameters, then its camera's
        free interior parameters (as in the thesis' Appendix A).
    correlation : (q, q) ndarray
    observations : int
        Points measured in the image.
    """

    name: str
    camera: str
    exterior: Exterior
    std: dict[str, float]
    correlation_names: tuple[str, ...]
    correlation: FloatArray
    observations: int


@dataclass(frozen=True)
class PointEstimates:
    """Adjusted object points (all the problem's points, in its order).

    Attributes
    ----------
    names : tuple of str
    xyz : (M, 3) ndarray
        X, Y, Z in mm.
    std : (M, 3) ndarray
        Standard deviations, mm (0 for fixed coordinates).
    covariance : (M, 3, 3) ndarray
        mm².
    axes : (M, 3) ndarray
        Semi-axes of the 1σ error ellipsoid, largest first, mm.
    directions : (M, 3, 3) ndarray
        Unit vectors of the axes as columns, in the order of ``axes``.
    rays : (M,) ndarray of int
        Images that observed each point.
    fixed : (M, 3) ndarray of bool
        Fixed (control) coordinates.
    """

    names: tuple[str, ...]
    xyz: FloatArray
    std: FloatArray
    covariance: FloatArray
    axes: FloatArray
    directions: FloatArray
    rays: np.ndarray
    fixed: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of point ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"no point named {name}", field="point") from None


@dataclass(frozen=True)
class ObservationSuspect:
    """An image coordinate that data snooping flags as a possible gross error.

    The bundle's observations are image coordinates of a point in one image, so a suspect names
    both (unlike :class:`spg.geometry.snooping.Suspect`, a coordinate of one point).
    """

    image: str
    point: str
    coordinate: str
    w: float
    v: float


@dataclass(frozen=True)
class BundleResult:
    """The outcome of :func:`~spg.geometry.bundle.adjust.adjust_bundle`.

    Attributes
    ----------
    converged : bool
        Whether the convergence criterion was met.
    reason : str
        How the iteration ended.
    iterations : int
        Solutions of the normal equations (accepted and rejected steps).
    sigma0 : float
        A-posteriori standard deviation of unit weight σ̂0 = sqrt(vᵀPv/f), mm of image
        (Eq. 2.27); NaN when ``dof == 0``.
    sigma0_apriori : float
        The a-priori σ0 (``image_std``), mm.
    dof : int
        Degrees of freedom f (observations, pseudo-observations included, minus unknowns).
    cost_history : tuple of float
        ``vᵀPv`` after each accepted step, starting with the provisional values.
    cameras : tuple of CameraEstimate
    images : tuple of ImageEstimate
    points : PointEstimates
    residuals : (N, 2) ndarray
        ``v`` per observation in the problem's order, image mm (Eq. 2.28).
    standardized : (N, 2) ndarray
        Standardized residuals (0 where an observation has no redundancy).
    redundancy : (N, 2) ndarray
        Redundancy numbers of the image coordinates.
    prior_redundancy : float
        Sum of the redundancy numbers of the pseudo-observations of weighted parameters (with
        ``redundancy.sum()`` it adds up to ``dof``).
    suspects : tuple of ObservationSuspect
        Coordinates with ``|w| > critical``, largest first.
    test : str
        The snooping test with its level and critical value.
    critical : float
    condition : float
        Condition number of the equilibrated reduced normal matrix at the solution.
    problem : BundleProblem
        The problem with the provisional values the adjustment started from.
    """

    converged: bool
    reason: str
    iterations: int
    sigma0: float
    sigma0_apriori: float
    dof: int
    cost_history: tuple[float, ...]
    cameras: tuple[CameraEstimate, ...]
    images: tuple[ImageEstimate, ...]
    points: PointEstimates
    residuals: FloatArray
    standardized: FloatArray
    redundancy: FloatArray
    prior_redundancy: float
    suspects: tuple[ObservationSuspect, ...]
    test: str
    critical: float
    condition: float
    problem: BundleProblem

    def image(self, name: str) -> ImageEstimate:
        """The image named ``name``."""
        for im in self.images:
            if im.name == name:
                return im
        raise InputError(f"no image named {name}", field="image")

    def camera_estimate(self, name: str) -> CameraEstimate:
        """The camera named ``name``."""
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise InputError(f"no camera named {name}", field="camera")

    def camera(self, image: str) -> Camera:
        """The adjusted collinearity :class:`Camera` of one image (for intersection etc.).

        Raises
        ------
        InputError
            When the camera carries El-Hakim or affinity parameters, which
            :class:`~spg.geometry.camera.Camera` does not model.
        """
        im = self.image(image)
        cam = self.camera_estimate(im.camera)
        if cam.model is AdditionalParameters.EL_HAKIM or cam.affinity:
            raise InputError(
                f"camera {cam.name}: a collinearity Camera models Brown's distortion only, not "
                f"the '{cam.model.value}' set{' with affinity' if cam.affinity else ''}",
                field="camera",
            )
        v = cam.values
        distortion = None
        if cam.model is AdditionalParameters.BROWN:
            distortion = BrownDistortion(*(v.get(n, 0.0) for n in BrownDistortion.NAMES))
        interior = Interior(
            c=v["c"], xp=v.get("xp", 0.0), yp=v.get("yp", 0.0), distortion=distortion
        )
        return Camera(interior, im.exterior)
