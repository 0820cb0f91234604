"""The session state machine that enforces the order of the stages of thesis chapter 8.

The stages and what each needs:

1. **Calibration** (§8.1) of every configured camera — always allowed.
2. **Calibration check** (§8.1.5, §9.1) — needs an accepted calibration of every camera.
3. **System check** (§8.3) — needs a passed calibration check of the *current* calibrations.
4. **Positioning** (§8.4) — needs a passed system check for the current calibrations.
5. **Monitoring / beam on** (§8.5) — needs a positioning that ended within tolerance, after the
   system check, for the plan being treated, and no movement or fault since.

A new calibration invalidates every check made with the old one; a failed system check requires
recalibration (§8.3); a monitoring hold requires positioning again.  Every refusal raises
:class:`~spg.errors.StageRefused` naming the missing step, e.g. ``"positioning needs a passed
system check for calibrations 12, 13, 14"``.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

from spg.errors import StageRefused

__all__ = ["Session", "Stage"]


class Stage(enum.Enum):
    """The workflow stages, in order."""

    CALIBRATION = "calibration"
    CALIBRATION_CHECK = "calibration check"
    SYSTEM_CHECK = "system check"
    POSITIONING = "positioning"
    MONITORING = "monitoring"


def _ids(calibrations: Mapping[str, int]) -> str:
    return ", ".join(str(v) for v in sorted(calibrations.values()))


@dataclass(frozen=True)
class Session:
    """Immutable session state; every transition returns a new :class:`Session`.

    Parameters
    ----------
    cameras : tuple of str
        The cameras that must be calibrated.
    calibrations : dict
        Current accepted calibration id per camera.
    calibration_check : frozenset of int or None
        Calibration ids of the last *passed* calibration check.
    system_check : frozenset of int or None
        Calibration ids of the last *passed* system check.
    positioned_plan : str or None
        Plan id of the last positioning that ended within tolerance (after the system check).
    """

    cameras: tuple[str, ...]
    calibrations: Mapping[str, int] = field(default_factory=dict)
    calibration_check: frozenset[int] | None = None
    system_check: frozenset[int] | None = None
    positioned_plan: str | None = None
    needs_recalibration: bool = False

    def __post_init__(self) -> None:
        if not self.cameras:
            raise StageRefused("a session needs at least one camera")
        unknown = set(self.calibrations) - set(self.cameras)
        if unknown:
            raise StageRefused(f"calibrations for unknown cameras: {', '.join(sorted(unknown))}")

    # ---- queries ---------------------------------------------------------------------------
    @property
    def current(self) -> frozenset[int]:
        """Calibration ids in force."""
        return frozenset(self.calibrations.values())

    def missing_cameras(self) -> list[str]:
        """Cameras without an accepted calibration."""
        return [c for c in self.cameras if c not in self.calibrations]

    def require(self, stage: Stage, plan_id: str | None = None) -> None:
        """Raise :class:`StageRefused` unless ``stage`` may run now.

        Parameters
        ----------
        stage : Stage
            The stage about to run.
        plan_id : str, optional
            For :attr:`Stage.MONITORING`, the plan to be treated.
        """
        if stage is Stage.CALIBRATION:
            return
        missing = self.missing_cameras()
        if missing:
            raise StageRefused(
                f"{stage.value} needs an accepted calibration of camera(s) {', '.join(missing)}"
            )
        if self.needs_recalibration:
            raise StageRefused(
                f"{stage.value} needs a recalibration: the system check failed for "
                f"calibrations {_ids(self.calibrations)}"
            )
        if stage is Stage.CALIBRATION_CHECK:
            return
        if self.calibration_check != self.current:
            raise StageRefused(
                f"{stage.value} needs a passed calibration check for calibrations "
                f"{_ids(self.calibrations)}"
            )
        if stage is Stage.SYSTEM_CHECK:
            return
        if self.system_check != self.current:
            raise StageRefused(
                f"{stage.value} needs a passed system check for calibrations "
                f"{_ids(self.calibrations)}"
            )
        if stage is Stage.POSITIONING:
            return
        if self.positioned_plan is None or (
            plan_id is not None and plan_id != self.positioned_plan
        ):
            wanted = f"plan {plan_id}" if plan_id is not None else "the plan"
            raise StageRefused(f"monitoring needs a positioning within tolerance for {wanted}")

    # ---- transitions -----------------------------------------------------------------------
    def calibrated(self, camera: str, calibration_id: int) -> Session:
        """An accepted calibration of ``camera``: every check made before it lapses."""
        if camera not in self.cameras:
            raise StageRefused(f"camera {camera!r} is not part of this session")
        calibrations = dict(self.calibrations)
        calibrations[camera] = calibration_id
        return replace(
            self,
            calibrations=calibrations,
            calibration_check=None,
            system_check=None,
            positioned_plan=None,
            needs_recalibration=False,
        )

    def calibration_checked(self, calibration_ids: Iterable[int], passed: bool) -> Session:
        """The calibration check ran on ``calibration_ids``."""
        self.require(Stage.CALIBRATION_CHECK)
        ids = frozenset(calibration_ids)
        self._same_calibrations(ids, Stage.CALIBRATION_CHECK)
        return replace(
            self, calibration_check=ids if passed else None, system_check=None, positioned_plan=None
        )

    def system_checked(self, calibration_ids: Iterable[int], passed: bool) -> Session:
        """The system check (§8.3) ran; a failure demands recalibration."""
        self.require(Stage.SYSTEM_CHECK)
        ids = frozenset(calibration_ids)
        self._same_calibrations(ids, Stage.SYSTEM_CHECK)
        if passed:
            return replace(self, system_check=ids, positioned_plan=None)
        return replace(self, system_check=None, positioned_plan=None, needs_recalibration=True)

    def positioned(self, plan_id: str, within_tolerance: bool) -> Session:
        """A positioning run (§8.4) ended; only one within tolerance allows the beam."""
        self.require(Stage.POSITIONING)
        return replace(self, positioned_plan=plan_id if within_tolerance else None)

    def held(self) -> Session:
        """Monitoring dropped the beam (movement or fault): positioning must be repeated."""
        return replace(self, positioned_plan=None)

    def _same_calibrations(self, ids: frozenset[int], stage: Stage) -> None:
        if ids != self.current:
            raise StageRefused(
                f"{stage.value} ran on calibrations {', '.join(map(str, sorted(ids)))} but "
                f"calibrations {_ids(self.calibrations)} are current"
            )
