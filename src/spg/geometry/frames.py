"""Rigid transforms that carry their frames: ``beam_from_patient`` maps patient mm to beam mm.

A :class:`RigidTransform` names its ``source`` and ``target`` frame (in that order, as
:class:`~spg.geometry.similarity.Similarity` does) and holds the 4×4 homogeneous
matrix acting on column vectors.  Composition checks the frames, so a transform can never be
applied in the wrong direction unnoticed::

    beam_from_scan = beam_from_patient @ patient_from_scan      # fine
    beam_from_patient @ beam_from_scan                          # InputError: frames do not chain

Frame names used by the room model: ``beam`` (§6.2), ``frame`` (the control frame's local
survey system), ``patient`` (the scan/CT system of the patient's head), ``chair_zero``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.rotation import matrix_from_axis_angle, rot_x, rot_y, rot_z
from spg.geometry.validate import FloatArray, as_array

__all__ = ["RigidTransform"]

_ORTHO_TOL = 1e-9


@dataclass(frozen=True)
class RigidTransform:
    """A proper rigid motion from frame ``source`` to frame ``target``.

    Parameters
    ----------
    source, target : str
        Frame names; the transform is ``<target>_from_<source>`` (pass them by keyword:
        ``RigidTransform(source="patient", target="beam", matrix=M)``).
    matrix : (4, 4) array_like
        Homogeneous matrix ``[[R, t], [0, 1]]`` with ``R`` a rotation (orthonormal, det +1):
        ``p_target = R·p_source + t`` (mm).

    Raises
    ------
    InputError
        When the matrix is not a proper rigid motion or a frame name is empty.
    """

    source: str
    target: str
    matrix: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("source", "target"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise InputError("a frame name must be a non-empty string", field=name)
        M = as_array(self.matrix, (4, 4), f"{self.name} matrix").copy()
        R = M[:3, :3]
        if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=_ORTHO_TOL):
            raise InputError("the last row must be [0, 0, 0, 1]", field=self.name)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-7) or np.linalg.det(R) < 0:
            raise InputError("the rotation part is not a proper rotation", field=self.name)
        M.setflags(write=False)
        object.__setattr__(self, "matrix", M)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_parts(
        cls, source: str, target: str, rotation: ArrayLike, translation: ArrayLike
    ) -> RigidTransform:
        """Build from ``R`` (3, 3) and ``t`` (3,) mm with ``p_target = R·p_source + t``."""
        M = np.eye(4)
        M[:3, :3] = as_array(rotation, (3, 3), "rotation")
        M[:3, 3] = as_array(translation, (3,), "translation")
        return cls(source, target, M)

    @classmethod
    def identity(cls, source: str, target: str) -> RigidTransform:
        """The identity between two frames that coincide."""
        return cls(source, target, np.eye(4))

    @classmethod
    def from_rotation_vector(
        cls, source: str, target: str, rotvec_deg: ArrayLike, translation: ArrayLike
    ) -> RigidTransform:
        """Build from a rotation vector ``θ·axis`` in **degrees** and a translation in mm."""
        v = np.radians(as_array(rotvec_deg, (3,), "rotvec_deg"))
        return cls.from_parts(source, target, matrix_from_axis_angle(v), translation)

    @classmethod
    def from_beam_angles(
        cls,
        source: str,
        target: str,
        alpha_deg: float = 0.0,
        beta_deg: float = 0.0,
        gamma_deg: float = 0.0,
        translation: ArrayLike = (0.0, 0.0, 0.0),
    ) -> RigidTransform:
        """Build from beam angles in degrees and a translation in mm.

        ``R = Rz(γ)·Rx(β)·Ry(α)`` about the target frame's axes (the order of
        :class:`~spg.geometry.motion.PatientMotion`), then the translation.
        """
        R = (
            rot_z(np.radians(gamma_deg))
            @ rot_x(np.radians(beta_deg))
            @ rot_y(np.radians(alpha_deg))
        )
        return cls.from_parts(source, target, R, translation)

    # ----------------------------------------------------------------- access
    @property
    def name(self) -> str:
        """``"<target>_from_<source>"``."""
        return f"{self.target}_from_{self.source}"

    @property
    def rotation(self) -> FloatArray:
        """``(3, 3)`` rotation part."""
        return self.matrix[:3, :3]

    @property
    def translation(self) -> FloatArray:
        """``(3,)`` translation part, mm (the source origin in the target frame)."""
        return self.matrix[:3, 3]

    # ----------------------------------------------------------------- use
    def apply(self, points: ArrayLike) -> FloatArray:
        """Map ``(N, 3)`` points (mm) from ``source`` to ``target``."""
        p = as_array(points, (None, 3), f"points for {self.name}")
        return p @ self.rotation.T + self.translation

    def apply_vectors(self, vectors: ArrayLike) -> FloatArray:
        """Rotate ``(N, 3)`` direction vectors (normals) from ``source`` to ``target``."""
        v = as_array(vectors, (None, 3), f"vectors for {self.name}")
        return v @ self.rotation.T

    def inverse(self) -> RigidTransform:
        """``<source>_from_<target>``."""
        R = self.rotation
        return RigidTransform.from_parts(
            source=self.target,
            target=self.source,
            rotation=R.T,
            translation=-(R.T @ self.translation),
        )

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        """Compose ``a_from_b @ b_from_c → a_from_c``; mismatched frames raise."""
        if not isinstance(other, RigidTransform):
            return NotImplemented
        if self.source != other.target:
            raise InputError(
                f"cannot compose {self.name} with {other.name}: "
                f"'{self.source}' is not '{other.target}'"
            )
        return RigidTransform(
            source=other.source, target=self.target, matrix=self.matrix @ other.matrix
        )

    def relabel(self, source: str, target: str) -> RigidTransform:
        """The same matrix between other frame names (e.g. a pose read from a device)."""
        return RigidTransform(source, target, self.matrix)
