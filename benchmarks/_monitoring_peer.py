"""What the monitoring benchmarks share: a replayed frame source, a scaled synthetic scene
(many cameras × many targets, known truth) and the independent numpy peer.

The peer makes the same decisions as SPG's loop, written independently as a numpy user who
knows the field would write them (nothing of SPG's monitoring path is used):

* per camera, one fancy-indexed gather of all its windows and the centre of gravity of
  ``max(g − t, 0)`` inside each window (§4.3.1) in ``float32`` (exact for 8-bit grey values),
  from the windows' row and column sums, vectorised over the windows;
* the camera's own undistortion of all its centroids at once;
* the N-view linear triangulation of every target at once by the normal equations of its
  rays (``(x·p₃ − p₁)·X̃ = 0``, ``(y·p₃ − p₂)·X̃ = 0``, inhomogeneous in X, solved for all
  targets by one batched ``np.linalg.solve``; the padding rays of targets seen by fewer
  cameras are zero rows) — faster than, and as accurate as, the SVD form;
* the tolerance test of every target, then the rigid (Kabsch) fit of the targets by one 3×3
  SVD carrying the tumour and entry points, and their tolerance test.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from spg.devices.protocols import Frame
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.dlt import DLTCamera
from spg.geometry.pixel import PixelGeometry
from spg.workflow.monitoring.run import MonitoringReference, prepare_monitoring

__all__ = ["Replay", "ReplaySource", "peer_times", "scaled_scene"]


@dataclass
class Replay:
    """A bank of rendered grabs and what monitoring needs to process them."""

    cameras: list[DLTCamera]
    names: tuple[str, ...]
    reference: MonitoringReference
    thresholds: list[int]
    bank: list[tuple[tuple[Frame, ...], np.ndarray]]
    """(frames, true (K + 2,) displacements) per grab."""
    interval_s: float


class ReplaySource:
    """The bank replayed with fresh frame numbers and capture times (a FrameSource).

    ``paced`` replays in real time like a camera: frame ``k`` (capture time ``k·interval``) is
    not delivered before that time on ``time.perf_counter``; ``late_reads`` counts the frames
    asked for more than one interval after their capture (the loop overran a period).
    """

    def __init__(self, replay: Replay, *, paced: bool = False) -> None:
        self.replay = replay
        self.k = -1
        self.paced = paced
        self.t0 = 0.0  # the first read's time: set-up before it does not count as late
        self.late_reads = 0

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.replay.names

    def read(self) -> tuple[Frame, ...]:
        self.k += 1
        k = self.k
        frames, _ = self.replay.bank[k % len(self.replay.bank)]
        stamp = k * self.replay.interval_s
        if k == 0:
            self.t0 = time.perf_counter()
        if self.paced:  # like a camera: frame k is captured at k·interval and not before
            wait = self.t0 + stamp - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            elif wait < -self.replay.interval_s:
                self.late_reads += 1  # the loop came back more than a period after its frame
        return tuple(Frame(f.camera, k, stamp, f.image) for f in frames)

    def truth(self, number: int) -> np.ndarray:
        return self.replay.bank[number % len(self.replay.bank)][1]

    def close(self) -> None:
        pass


def _fibonacci_cap(n: int, radius_mm: float, max_polar_deg: float) -> np.ndarray:
    """``n`` points spread evenly on a spherical cap around +Z, mm."""
    k = np.arange(n) + 0.5
    cos_max = np.cos(np.radians(max_polar_deg))
    z = 1.0 - k / n * (1.0 - cos_max)
    r = np.sqrt(1.0 - z * z)
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    return radius_mm * np.column_stack([r * np.cos(phi), r * np.sin(phi), z - 0.5])


def scaled_scene(
    n_cameras: int, n_targets: int, *, seed: int = 0, bank: int = 8, distance_mm: float = 2000.0
) -> Replay:
    """``n_cameras`` 2048 × 1536 cameras on a ring above ``n_targets`` targets on a head-sized
    spherical cap (4 mm targets), each rendered as a Gaussian blob on noise; a still patient.
    """
    rng = np.random.default_rng(seed)
    pixel = PixelGeometry.centred(0.00345, 0.00345, 2048, 1536)
    cameras = []
    for i in range(n_cameras):
        a = 2 * np.pi * i / n_cameras
        centre = (distance_mm * 0.6 * np.cos(a), distance_mm * 0.6 * np.sin(a), distance_mm * 0.8)
        ext = Exterior.look_at(centre, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        cameras.append(DLTCamera.from_camera(Camera(Interior(c=-16.0), ext, pixel)))
    targets = _fibonacci_cap(n_targets, 110.0, 70.0)
    names = tuple(f"cam{i + 1}" for i in range(n_cameras))
    ids = tuple(f"T{k + 1}" for k in range(n_targets))
    reference = MonitoringReference(
        ids, targets, np.array([0.0, 0.0, -60.0]), np.array([120.0, 0.0, -40.0]), 4.0
    )
    px = [cam.project_pixel(targets) for cam in cameras]
    frames_bank = []
    zeros = np.zeros(n_targets + 2)
    for f in range(bank):
        frames = []
        for c in range(n_cameras):
            image = 20.0 + rng.normal(0.0, 2.0, (1536, 2048))
            # Facing each camera roughly: 4 mm at ~2 m through 16 mm ≈ 9 px across.
            for u, v in px[c]:
                cu, cv = round(u), round(v)
                if not (8 <= cu < 2040 and 8 <= cv < 1528):
                    continue
                cols = np.arange(cu - 8, cu + 9)
                rows = np.arange(cv - 8, cv + 9)
                g = 180.0 * np.exp(
                    -0.5 * (((cols[None, :] - u) / 2.0) ** 2 + ((rows[:, None] - v) / 2.0) ** 2)
                )
                image[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] += g
            frames.append(
                Frame(names[c], f, f * 0.01, np.clip(np.rint(image), 0, 255).astype(np.uint8))
            )
        frames_bank.append((tuple(frames), zeros))
    return Replay(cameras, names, reference, [60] * n_cameras, frames_bank, 0.01)


def peer_times(replay: Replay, frames: int, tolerance_mm: float = 2.0) -> np.ndarray:
    """The same decisions, independently written (see the module notes), ms per frame.

    Uses SPG only for the window layout (which windows are trusted, their sizes), so that both
    sides centre the same pixels.
    """
    layout = prepare_monitoring(replay.cameras, replay.names, replay.reference, replay.thresholds)
    rays = layout.usable_rays()
    monitored = list(layout.monitored)
    row_of = {k: n for n, k in enumerate(monitored)}
    K = len(monitored)
    cams = replay.cameras
    per_camera = []
    for c, cam in enumerate(cams):
        mine = [r for r in rays if r.camera == c]
        assert cam.pixel is not None
        h, w = cam.pixel.height, cam.pixel.width
        half = np.array([r.half_px for r in mine], dtype=np.int64)
        hw, hh = int(half[:, 0].max()), int(half[:, 1].max())
        dc, dr = np.arange(-hw, hw + 1), np.arange(-hh, hh + 1)
        centre = np.rint(np.array([r.predicted_px for r in mine])).astype(np.int64)
        cols = np.clip(centre[:, 0:1] + dc, 0, w - 1)
        rows = np.clip(centre[:, 1:2] + dr, 0, h - 1)
        index = rows[:, :, None] * w + cols[:, None, :]
        mask = (np.abs(dr)[None, :, None] <= half[:, None, None, 1]) & (
            np.abs(dc)[None, None, :] <= half[:, None, None, 0]
        )
        per_camera.append(
            (
                np.array([row_of[r.target] for r in mine], dtype=np.int64),
                index,
                mask.astype(np.float32),
                cols.astype(np.float32),
                rows.astype(np.float32),
                np.float32(replay.thresholds[c]),
            )
        )
    # Rays of every target padded to the most views; a padding slot has zero rows.
    n_max = max(sum(1 for r in rays if r.target == k) for k in monitored)
    slot_camera = np.zeros((K, n_max), dtype=np.int64)
    slot_used = np.zeros((K, n_max), dtype=bool)
    filled = np.zeros(K, dtype=np.int64)
    for r in rays:
        n = row_of[r.target]
        slot_camera[n, filled[n]] = r.camera
        slot_used[n, filled[n]] = True
        filled[n] += 1
    P = np.stack([cam.projection_matrix for cam in cams])[slot_camera]  # (K, n, 3, 4)
    weight = slot_used[:, :, None, None].astype(np.float64)
    ref = replay.reference.targets_beam_mm[monitored]
    ref_mean = ref.mean(axis=0)
    ref0 = ref - ref_mean
    points = np.vstack([replay.reference.tumour_beam_mm, replay.reference.entry_beam_mm])
    ideal = np.zeros((len(cams), K, 2))
    tol_sq = tolerance_mm * tolerance_mm
    times = np.empty(frames)
    with threadpool_limits(limits=1, user_api="blas"):  # as the loop's runner does: fair
        for i in range(frames):
            grab, _ = replay.bank[i % len(replay.bank)]
            t0 = time.perf_counter()
            for c, (targets, index, mask, cols, rows, t) in enumerate(per_camera):
                g = grab[c].image.reshape(-1)[index].astype(np.float32)
                wts = np.maximum(g - t, np.float32(0.0)) * mask
                cs = wts.sum(axis=1, dtype=np.float64)  # (k, w) column sums
                rs = wts.sum(axis=2, dtype=np.float64)  # (k, h) row sums
                s = cs.sum(axis=1)
                if not np.all(s > 0.0):
                    raise RuntimeError("peer: a target is absent")
                xy = np.column_stack([(cs * cols).sum(axis=1) / s, (rs * rows).sum(axis=1) / s])
                cam = cams[c]
                assert cam.pixel is not None
                ideal[c, targets] = cam.undistort(cam.pixel.to_image_mm(xy))
            x = ideal[slot_camera, np.arange(K)[:, None]]  # (K, n, 2)
            # (x·p3 − p1, y·p3 − p2) per ray: A·X = b with A the first 3 columns.
            rows_ = (x[..., None] * P[:, :, 2:3, :] - P[:, :, :2, :]) * weight  # (K, n, 2, 4)
            A = rows_[..., :3].reshape(K, -1, 3)
            b = -rows_[..., 3].reshape(K, -1)
            At = A.transpose(0, 2, 1)
            X = np.linalg.solve(At @ A, (At @ b[..., None]))[..., 0]
            d = X - ref
            if not np.all(np.einsum("ij,ij->i", d, d) <= tol_sq):
                raise RuntimeError("peer: a target moved")
            mean = X.mean(axis=0)
            U, _, Vt = np.linalg.svd((X - mean).T @ ref0)
            R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
            moved = mean + (points - ref_mean) @ R.T - points
            if not np.all(np.einsum("ij,ij->i", moved, moved) <= tol_sq):
                raise RuntimeError("peer: tumour or entry moved")
            times[i] = (time.perf_counter() - t0) * 1e3
    return times
