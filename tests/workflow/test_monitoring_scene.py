"""A small synthetic monitoring scene with known truth, shared by the monitoring tests.

Three 512 × 512 cameras about 2.5 m from eight reference targets on a face-like patch, each
target drawn as a Gaussian blob at its exact projection; a frame source whose patient motion,
hidden targets, image offsets and frame faults are scripted per frame; and an interlock spy.
The tests at the bottom check the scene itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from spg.devices.frame_guard import GuardSettings
from spg.devices.protocols import Frame, PermitChange, PermitState
from spg.devices.rig import GuardedRig
from spg.errors import StageRefused
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DLTCamera
from spg.geometry.pixel import PixelGeometry
from spg.geometry.rotation import matrix_from_axis_angle
from spg.workflow.monitoring.types import MonitoringReference

NAMES = ("cam1", "cam2", "cam3")
THRESHOLDS = (60, 60, 60)
INTERVAL_S = 0.04  # 25 frames per second (CCIR, §9.4)

#: Reference targets on a gently curved patch facing +Z, mm.
TARGETS = np.array(
    [
        [0.0, 0.0, 10.0],
        [0.0, 45.0, 5.0],
        [40.0, 30.0, 0.0],
        [-42.0, 28.0, 0.0],
        [45.0, -10.0, -5.0],
        [-48.0, -8.0, -5.0],
        [20.0, 70.0, -12.0],
        [-22.0, 72.0, -12.0],
    ]
)
IDS = tuple(f"R{k + 1}" for k in range(len(TARGETS)))
TUMOUR = np.array([0.0, 0.0, -80.0])
ENTRY = np.array([140.0, 0.0, -60.0])


def make_cameras(distortion: BrownDistortion | None = None) -> list[DLTCamera]:
    """Three calibrated cameras converging on the origin (two sides and one from above)."""
    pixel = PixelGeometry.centred(0.0117, 0.0088, 512, 512)
    centres = [(-1800.0, 0.0, 1800.0), (1800.0, 0.0, 1800.0), (0.0, 1800.0, 1800.0)]
    ups = [(0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)]
    out = []
    for centre, up in zip(centres, ups, strict=True):
        cam = Camera(
            Interior(c=-25.0, distortion=distortion), Exterior.look_at(centre, (0, 0, 0), up), pixel
        )
        out.append(DLTCamera.from_camera(cam))
    return out


def reference(**kwargs: object) -> MonitoringReference:
    """The scene's reference (desired positions = the true start positions)."""
    return MonitoringReference(IDS, TARGETS, TUMOUR, ENTRY, 8.0, plan_id="P1", **kwargs)  # type: ignore[arg-type]


Motion = Callable[[int], tuple[np.ndarray, np.ndarray]]
"""Frame index → (R, t): points move to ``R·p + t`` (a rigid motion of the head)."""


def still(_: int) -> tuple[np.ndarray, np.ndarray]:
    return np.eye(3), np.zeros(3)


def rotation_about(pivot: np.ndarray, rotvec_deg: np.ndarray, start: int, ramp: int = 1) -> Motion:
    """A rotation about ``pivot`` reached over ``ramp`` frames from frame ``start``."""

    def motion(i: int) -> tuple[np.ndarray, np.ndarray]:
        f = min(max((i - start + 1) / ramp, 0.0), 1.0)
        R = matrix_from_axis_angle(np.radians(np.asarray(rotvec_deg) * f))
        return R, pivot - R @ pivot

    return motion


def shift(translation_mm: np.ndarray, start: int, ramp: int = 1) -> Motion:
    """A translation reached linearly over ``ramp`` frames from frame ``start``."""

    def motion(i: int) -> tuple[np.ndarray, np.ndarray]:
        f = min(max((i - start + 1) / ramp, 0.0), 1.0)
        return np.eye(3), f * np.asarray(translation_mm, dtype=float)

    return motion


def sway(amplitude_mm: float = 0.2, period_frames: int = 100) -> Motion:
    """Breathing-like sway, mostly vertical."""

    def motion(i: int) -> tuple[np.ndarray, np.ndarray]:
        s = np.sin(2 * np.pi * i / period_frames)
        return np.eye(3), amplitude_mm * s * np.array([0.2, 1.0, 0.5])

    return motion


@dataclass
class Script:
    """What goes wrong when (by grab index)."""

    hide: Mapping[int, tuple[int, int]] = field(default_factory=dict)
    """grab → (camera, target) not drawn from that grab on."""
    offset_px: Mapping[int, tuple[int, int, float, float]] = field(default_factory=dict)
    """grab → (camera, target, d_col, d_row): that target's image shifted from that grab on."""
    drop: frozenset[int] = frozenset()
    """grabs after which one frame number is skipped."""
    freeze: frozenset[int] = frozenset()
    """grabs that repeat the previous image under a new number."""
    duplicate: frozenset[int] = frozenset()
    """grabs that repeat the previous frame number."""
    desync: frozenset[int] = frozenset()
    """grabs where the last camera is captured 20 ms late."""
    gap_s: Mapping[int, float] = field(default_factory=dict)
    """grab → extra seconds added to the capture time from that grab on (a late frame)."""


class SyntheticSource:
    """A frame source rendering the scene (a :class:`~spg.devices.rig.FrameSource`)."""

    def __init__(
        self,
        cameras: list[DLTCamera],
        motion: Motion = still,
        script: Script | None = None,
        seed: int = 0,
        peak: float = 180.0,
    ) -> None:
        self.camera_models = cameras
        self.motion = motion
        self.script = script or Script()
        self.peak = peak
        rng = np.random.default_rng(seed)
        self._banks = [
            [
                np.clip(20.0 + rng.normal(0.0, 2.0, (512, 512)), 0, 255).astype(np.uint8)
                for _ in range(3)
            ]
            for _ in cameras
        ]
        self._index = 0
        self._number = -1
        self._hidden: set[tuple[int, int]] = set()
        self._offsets: dict[tuple[int, int], tuple[float, float]] = {}
        self._extra_s = 0.0
        self._previous: tuple[Frame, ...] | None = None
        self.positions: dict[int, np.ndarray] = {}
        """frame number → (K + 2, 3) true positions of targets, tumour, entry."""

    @property
    def cameras(self) -> tuple[str, ...]:
        return NAMES

    def truth(self, frame_number: int) -> np.ndarray:
        """(K + 2,) true displacements in the frame with that number (a TruthSource)."""
        start = np.vstack([TARGETS, TUMOUR, ENTRY])
        return np.linalg.norm(self.positions[frame_number] - start, axis=1)

    def read(self) -> tuple[Frame, ...]:
        i = self._index
        self._index += 1
        s = self.script
        if i in s.hide:
            self._hidden.add(s.hide[i])
        if i in s.offset_px:
            c, k, dc, dr = s.offset_px[i]
            self._offsets[(c, k)] = (dc, dr)
        if i in s.gap_s:
            self._extra_s += s.gap_s[i]
        if i in s.duplicate and self._previous is not None:
            return self._previous
        self._number += 2 if (i - 1) in s.drop else 1
        number = self._number
        stamp = number * INTERVAL_S + self._extra_s
        R, t = self.motion(i)
        points = np.vstack([TARGETS, TUMOUR, ENTRY]) @ R.T + t
        self.positions[number] = points
        frames = []
        for c, cam in enumerate(self.camera_models):
            if i in s.freeze and self._previous is not None:
                image = self._previous[c].image
            else:
                image = self._render(c, cam, points[: len(TARGETS)], i)
            late = 0.02 if (i in s.desync and c == len(NAMES) - 1) else 0.0
            frames.append(Frame(NAMES[c], number, stamp + late, image))
        self._previous = tuple(frames)
        return self._previous

    def _render(self, c: int, cam: DLTCamera, targets: np.ndarray, i: int) -> np.ndarray:
        image = self._banks[c][i % 3].astype(np.float64)
        px = cam.project_pixel(targets)
        assert cam.pixel is not None
        for k, (u, v) in enumerate(px):
            if (c, k) in self._hidden:
                continue
            du, dv = self._offsets.get((c, k), (0.0, 0.0))
            u, v = u + du, v + dv
            # An 8 mm disc at ~2.5 m through 25 mm: radius ≈ 3.4 columns, 4.5 rows.
            sx, sy = 1.6, 2.1
            cu, cv = round(u), round(v)
            cols = np.arange(cu - 8, cu + 9)
            rows = np.arange(cv - 10, cv + 11)
            g = self.peak * np.exp(
                -0.5 * (((cols[None, :] - u) / sx) ** 2 + ((rows[:, None] - v) / sy) ** 2)
            )
            image[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] += g
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)

    def close(self) -> None:
        pass


def rig(
    motion: Motion = still,
    script: Script | None = None,
    *,
    cameras: list[DLTCamera] | None = None,
    guard: GuardSettings | None = None,
    seed: int = 0,
) -> tuple[GuardedRig, SyntheticSource]:
    """A guarded rig over the synthetic source (the guard checks counters, freezes, sync)."""
    source = SyntheticSource(cameras or make_cameras(), motion, script, seed)
    return GuardedRig(source, guard or GuardSettings()), source


class SpyInterlock:
    """An in-memory :class:`~spg.devices.protocols.Interlock` that records every call.

    ``fail_heartbeat_at`` makes the n-th heartbeat (0-based) find the permit lost (FAULT), as a
    missed keeper refresh or a relay fault would.
    """

    def __init__(self, fail_heartbeat_at: int | None = None, refuse: bool = False) -> None:
        self._state = PermitState.OFF
        self._changes: list[PermitChange] = []
        self.calls: list[str] = []
        self.heartbeats = 0
        self.fail_heartbeat_at = fail_heartbeat_at
        self.refuse = refuse
        self.time = 0.0

    def _change(self, state: PermitState, reason: str) -> PermitChange:
        self.time += 1.0
        change = PermitChange(self.time, state, reason)
        self._state = state
        self._changes.append(change)
        return change

    @property
    def state(self) -> PermitState:
        return self._state

    @property
    def changes(self) -> tuple[PermitChange, ...]:
        return tuple(self._changes)

    def request_permit(self, reason: str) -> PermitChange:
        self.calls.append("request")
        if self.refuse:
            raise StageRefused("no heartbeat")
        return self._change(PermitState.ON, f"requested: {reason}")

    def heartbeat(self) -> PermitState:
        self.calls.append("heartbeat")
        if self.fail_heartbeat_at is not None and self.heartbeats == self.fail_heartbeat_at:
            self._change(PermitState.FAULT, "heartbeat missed")
        self.heartbeats += 1
        return self._state

    def drop(self, reason: str) -> PermitChange:
        self.calls.append("drop")
        state = PermitState.FAULT if self._state is PermitState.FAULT else PermitState.OFF
        return self._change(state, f"dropped: {reason}")

    def close(self) -> None:
        self.calls.append("close")
        if self._state is PermitState.ON:
            self.drop("closed")


# ------------------------------------------------------------------------------ scene checks


def test_scene_targets_are_seen_and_separate():
    cams = make_cameras()
    for cam in cams:
        px = cam.project_pixel(TARGETS)
        assert np.all((px > 30) & (px < 480))
        d = np.linalg.norm(px[:, None] - px[None], axis=-1) + 1e3 * np.eye(len(px))
        assert d.min() > 20.0  # windows of about ±10 px never see a neighbour


def test_source_draws_targets_and_scripts_faults():
    source = SyntheticSource(make_cameras(), script=Script(hide={1: (0, 2)}, drop=frozenset({1})))
    f0 = source.read()
    f1 = source.read()
    f2 = source.read()
    assert [f.frame_number for f in (f0[0], f1[0], f2[0])] == [0, 1, 3]
    u, v = np.rint(make_cameras()[0].project_pixel(TARGETS[2:3])[0]).astype(int)
    assert f0[0].image[v, u] > 150
    assert f1[0].image[v, u] < 40
    assert np.allclose(source.truth(3), 0.0)
