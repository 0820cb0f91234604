"""The native frame kernel (spg/native/monitor.c) against the numpy path it replaces: the same
sums and centroids bit for bit, the same intersections and point transfer to the last bits,
on seeded frames with moving, absent, edge-touching, saturated and shifted-block windows,
bright and dark; and every refusal of the binding."""

from __future__ import annotations

import ctypes
import gc
import shutil
import threading
import weakref
from typing import Any, cast

import numpy as np
import pytest

import spg.native
from spg.devices.rig import GuardedRig
from spg.errors import InputError, ShapeError
from spg.geometry.monitoring import LinearisedIntersections, PointTransfer
from spg.geometry.windows import RayWindow, WindowLayout, WindowSettings, plan_windows
from spg.imaging.monitor_kernel import NativeFrame, native_frame
from spg.imaging.threshold import Polarity
from spg.imaging.window_centring import WindowCentring
from spg.native.build import NATIVE_DIR, build
from spg.workflow.monitoring.run import Fault, MonitoringSettings, run_monitoring
from tests.workflow.test_monitoring_scene import (
    ENTRY,
    INTERVAL_S,
    NAMES,
    TARGETS,
    THRESHOLDS,
    TUMOUR,
    Script,
    SpyInterlock,
    SyntheticSource,
    make_cameras,
    reference,
    sway,
)
from tests.workflow.test_monitoring_scene import shift as shift_by

CAMERAS = make_cameras()


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The installed library; under SPG_NATIVE=0 (the numpy run) one built here, so that the
    comparison runs on both."""
    loaded = spg.native.library()
    if loaded is not None:
        return loaded
    assert spg.native.status().reason == "disabled by SPG_NATIVE=0", spg.native.status().reason
    directory = tmp_path_factory.mktemp("native")
    for path in [*NATIVE_DIR.glob("*.c"), *NATIVE_DIR.glob("*.h")]:
        shutil.copy(path, directory / path.name)
    build(directory)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SPG_NATIVE", "1")
        lib, state = spg.native.load(directory)
    assert lib is not None, state.reason
    return lib


@pytest.fixture
def lib(library: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch) -> ctypes.CDLL:
    monkeypatch.setattr(spg.native, "library", lambda: library)
    return library


# A ninth target near camera 3's left edge: its small window fits, but the block (sized by
# the 20 mm target R1) is clamped at the image edge, so that the window sits off its centre.
EDGE_TARGET = np.array([[-300.0, -100.0, 0.0]])


def scene(diameters: np.ndarray, points: np.ndarray, **settings: float) -> tuple:
    layout = plan_windows(
        CAMERAS,
        NAMES,
        points,
        diameters,
        2.0,
        settings=WindowSettings(**settings) if settings else None,
    )
    return layout, layout.monitored


def solvers(layout, monitored, points, thresholds, polarity):
    centring = WindowCentring(layout, thresholds, polarity)
    targets = LinearisedIntersections(CAMERAS, points, centring.rays, monitored)
    transfer = PointTransfer(points[list(monitored)], np.vstack([TUMOUR, ENTRY]))
    return centring, targets, transfer


def frame_images(rng, points, shift_px, peak=180.0, saturate=False):
    """Blobs at each target's projection moved by ``shift_px`` (per target), sensor noise."""
    out = []
    for cam in CAMERAS:
        image = np.full((512, 512), 20.0)
        for (u, v), (du, dv) in zip(cam.project_pixel(points), shift_px, strict=True):
            c0, r0 = int(u + du) - 16, int(v + dv) - 16  # the blob's 33 × 33 patch
            rows, cols = np.mgrid[max(r0, 0) : min(r0 + 33, 512), max(c0, 0) : min(c0 + 33, 512)]
            image[rows, cols] += peak * np.exp(
                -0.5 * (((cols - u - du) / 1.6) ** 2 + ((rows - v - dv) / 2.1) ** 2)
            )
        image += rng.normal(0.0, 3.0, image.shape)
        if saturate:  # clipped highlights
            image[rng.random(image.shape) < 0.002] = 400.0
        out.append(np.clip(np.rint(image), 0, 255).astype(np.uint8))
    return out


def run_both(numpy_side, native_side, images):
    results = []
    for centring, targets, transfer in (numpy_side, native_side):
        centring.compute(images)
        targets.solve(centring.uv)
        # The loop fits the point transfer only to a frame whose targets are all located.
        finite = np.isfinite(targets.distance_sq).all()
        results.append(transfer.update(targets.displacement) if finite else [np.nan, np.nan])
    return results


def assert_same(numpy_side, native_side, points_a, points_b):
    (ca, ta, pa), (cb, tb, pb) = numpy_side, native_side
    np.testing.assert_array_equal(ca.sums, cb.sums)  # exact integer sums on both
    np.testing.assert_array_equal(ca.uv, cb.uv)  # the same operations in the same order
    np.testing.assert_array_equal(np.isnan(ta.stacked), np.isnan(tb.stacked))
    np.testing.assert_allclose(tb.stacked, ta.stacked, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(tb.distance_sq, ta.distance_sq, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(points_b, points_a, rtol=1e-9, atol=1e-15)
    if np.isfinite(points_a).all():
        np.testing.assert_allclose(pb.rotation, pa.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pb.mean_mm, pa.mean_mm, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("polarity", [Polarity.BRIGHT, Polarity.DARK])
def test_native_frames_equal_the_numpy_path(lib, polarity):
    points = np.vstack([TARGETS, EDGE_TARGET])
    diameters = np.array([20.0, 8.0, 10.0, 8.0, 12.0, 8.0, 6.0, 9.0, 8.0])
    layout, monitored = scene(diameters, points)
    assert 8 in monitored
    thresholds = (60, 70, 80) if polarity is Polarity.BRIGHT else (195, 185, 175)
    numpy_side = solvers(layout, monitored, points, thresholds, polarity)
    native_side = solvers(layout, monitored, points, thresholds, polarity)
    assert native_side[0].attach_native(native_side[1], native_side[2])
    assert not numpy_side[0].native and native_side[0].native
    rays = native_side[0].native_rays
    assert ((rays[:, 5] != rays[:, 7]) | (rays[:, 6] != rays[:, 8])).any()  # an off-centre block
    rng = np.random.default_rng(15)
    n = len(points)
    statuses = set()
    frames = [
        *(rng.normal(0.0, 0.6, (n, 2)) for _ in range(6)),  # sway within the windows
        np.tile([4.5, 0.0], (n, 1)),  # onto the borders
        np.tile([0.0, -5.5], (n, 1)),
        np.vstack([np.zeros((n - 1, 2)), [[40.0, 40.0]]]),  # one target gone from its window
    ]
    for k, shift in enumerate(frames):
        images = frame_images(rng, points, shift, saturate=k % 2 == 1)
        if polarity is Polarity.DARK:
            images = [255 - image for image in images]
        if k % 3 == 2:  # read-only images (a camera's own buffers) are read alike
            for image in images:
                image.flags.writeable = False
        a, b = run_both(numpy_side, native_side, images)
        assert_same(numpy_side, native_side, a, b)
        sums = numpy_side[0].sums
        statuses |= {"absent" if s[0] == 0 else "edge" if s[3] > 0 else "ok" for s in sums}
    # Absent and empty images: every ray NaN, every displacement NaN, the fit declined on both.
    blank = [np.full((512, 512), 20 if polarity is Polarity.BRIGHT else 235, np.uint8)] * 3
    a, b = run_both(numpy_side, native_side, blank)
    assert_same(numpy_side, native_side, a, b)
    assert np.isnan(native_side[1].distance_sq).all() and np.isnan(b).all()
    assert statuses == {"ok", "edge", "absent"}


def test_large_windows_and_a_three_target_scene_equal_the_numpy_path(lib):
    """Windows whose sums pass 2²⁴ (float64 on the numpy path), and the fewest targets a point
    transfer takes."""
    points = np.array([[0.0, 0.0, 10.0], [120.0, 20.0, 0.0], [-110.0, 90.0, 0.0]])
    layout, monitored = scene(np.full(3, 8.0), points, margin_px=20)
    numpy_side = solvers(layout, monitored, points, (60, 60, 60), Polarity.BRIGHT)
    native_side = solvers(layout, monitored, points, (60, 60, 60), Polarity.BRIGHT)
    assert native_side[0].attach_native(native_side[1], native_side[2])
    assert numpy_side[0]._dtype is np.float64
    rng = np.random.default_rng(7)
    for _ in range(3):
        images = frame_images(rng, points, rng.normal(0.0, 1.0, (3, 2)), peak=235.0)
        a, b = run_both(numpy_side, native_side, images)
        assert_same(numpy_side, native_side, a, b)


def test_the_kernel_results_are_consumed_once_and_only_for_their_own_buffers(lib):
    layout, monitored = scene(np.full(8, 8.0), TARGETS)
    centring, targets, transfer = solvers(layout, monitored, TARGETS, (60, 60, 60), Polarity.BRIGHT)
    assert centring.attach_native(targets, transfer)
    rng = np.random.default_rng(3)
    centring.compute(frame_images(rng, TARGETS, np.zeros((8, 2))))
    assert targets.kernel_uv is centring.uv and transfer.kernel_fit is not None
    # Another uv buffer is solved by numpy; the mark is left for the kernel's own.
    other = np.zeros_like(centring.uv)
    targets.solve(other)
    assert np.all(targets.displacement == 0.0) and targets.kernel_uv is centring.uv
    centring.compute(frame_images(rng, TARGETS, np.zeros((8, 2))))
    targets.solve(centring.uv)
    assert targets.kernel_uv is None
    kept = targets.displacement.copy()
    targets.solve(centring.uv)  # a second solve computes (the same values, by numpy)
    np.testing.assert_allclose(targets.displacement, kept, rtol=1e-12, atol=1e-18)
    # A displacement array that is not the kernel's is fitted by numpy, and the mark dropped.
    assert transfer.kernel_fit is not None
    assert transfer.update(np.zeros((8, 3))) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert transfer.kernel_fit is None


def test_refusals(lib):
    layout, monitored = scene(np.full(8, 8.0), TARGETS)
    centring, targets, transfer = solvers(layout, monitored, TARGETS, (60, 60, 60), Polarity.BRIGHT)
    kernel = NativeFrame(centring, targets, transfer, lib)
    good = [np.zeros((512, 512), np.uint8)] * 3
    with pytest.raises(ShapeError, match="camera 2 delivered"):
        kernel([*good[:2], np.zeros((512, 511), np.uint8)])
    with pytest.raises(ShapeError, match="camera 0 delivered"):
        kernel([np.zeros((512, 512), np.uint16), *good[1:]])
    with pytest.raises(ShapeError, match="C-contiguous"):
        kernel([np.zeros((512, 1024), np.uint8)[:, ::2], *good[1:]])
    assert targets.kernel_uv is None  # nothing marked after a refused frame
    # A window outside its image, a slot out of range: refused before any pointer is used.
    row_hi = int(centring.native_rays[0, 2])
    centring.native_rays[0, 2] = 512
    with pytest.raises(ShapeError, match="outside its image"):
        NativeFrame(centring, targets, transfer, lib)
    centring.native_rays[0, 2] = row_hi
    targets.ray_slots[0, 0] = len(centring.rays) + 1
    with pytest.raises(ShapeError, match="ray slot"):
        NativeFrame(centring, targets, transfer, lib)
    targets.ray_slots[0, 0] = 0
    # The kernel checks its plan again: its own table corrupted after the binding's checks.
    kernel._rays.flags.writeable = True
    kernel._rays[0, 4] = 4096
    with pytest.raises(RuntimeError, match="outside its camera's image"):
        kernel(good)


def test_a_second_thread_is_refused_while_a_frame_is_in_the_kernel(lib):
    # The call releases the GIL: a second caller would repoint the plan's image table (and
    # rewrite the buffers) under the first.  It is refused, and the first frame completes.
    (centring, targets, _), kernel, images = _kernel_and_frame(lib)
    expected = kernel(images)
    inside, release = threading.Event(), threading.Event()
    real = kernel._frame

    def slow(address):
        inside.set()
        release.wait(5.0)
        return real(address)

    kernel._frame = slow
    results = []
    first = threading.Thread(target=lambda: results.append(kernel(images)))
    first.start()
    assert inside.wait(5.0)
    kernel._frame = real
    others = [np.zeros_like(image) for image in images]
    with pytest.raises(RuntimeError, match="another thread"):
        kernel(others)
    release.set()
    first.join(5.0)
    assert results == [expected]
    assert targets.kernel_uv is centring.uv  # the first frame's results, marked
    assert kernel(images) == expected  # usable again once the first call has returned


def _kernel_and_frame(lib, seed=5):
    layout, monitored = scene(np.full(8, 8.0), TARGETS)
    sides = solvers(layout, monitored, TARGETS, (60, 60, 60), Polarity.BRIGHT)
    kernel = NativeFrame(*sides, lib)
    images = frame_images(np.random.default_rng(seed), TARGETS, np.zeros((8, 2)))
    return sides, kernel, images


def test_a_kernel_keeps_every_buffer_it_points_at(lib):
    # native_frame hands the kernel out: with the centring that made it gone, its sums, uv and
    # geometry must live on (the kernel writes them), not be freed under the plan's pointers.
    (centring, targets, transfer), kernel, images = _kernel_and_frame(lib)
    buffers = [weakref.ref(a) for a in (centring.sums, centring.uv, centring.native_geometry)]
    buffers += [weakref.ref(a) for a in (targets.operators, targets.stacked, targets.distance_sq)]
    del centring, targets, transfer
    gc.collect()
    assert all(b() is not None for b in buffers)
    assert np.isfinite(kernel(images))


def test_tables_changed_after_set_up_do_not_reach_the_kernel(lib):
    # The ray table and the slots were checked once: the kernel reads its own copies of them.
    (centring, targets, _), kernel, images = _kernel_and_frame(lib)
    expected = kernel(images)
    sums = centring.sums.copy()
    centring.native_rays[0, 4] = 1 << 40
    centring.native_rays[0, 10] = (1 << 63) - 1
    targets.ray_slots[0, 0] = 1 << 40
    assert kernel(images) == expected
    np.testing.assert_array_equal(centring.sums, sums)


@pytest.mark.parametrize(
    ("table", "index", "value", "message"),
    [
        ("_slots", (1, 1), 1 << 40, "ray slot"),
        ("_slots", (7, 0), -1, "ray slot"),
        ("_rays", (0, 10), (1 << 63) - 1, "outside"),  # win_col + hw overflowed int64
        ("_rays", (0, 9), -1, "outside"),
        ("_rays", (3, 5), -(1 << 62), "outside"),  # (row - block_row) * sum overflowed
        ("_rays", (2, 8), 1 << 62, "outside"),
    ],
)
def test_a_refused_plan_writes_nothing(lib, table, index, value, message):
    (centring, targets, _), kernel, images = _kernel_and_frame(lib)
    for buffer in (centring.sums, centring.uv, targets.stacked, targets.distance_sq):
        buffer.fill(7.0)
    corrupt = getattr(kernel, table)
    corrupt.flags.writeable = True
    corrupt[index] = value
    with pytest.raises(RuntimeError, match=message):
        kernel(images)
    for buffer in (centring.sums, centring.uv, targets.stacked, targets.distance_sq):
        assert np.all(buffer == 7.0)
    assert targets.kernel_uv is None


def test_without_the_library_the_numpy_path_stays(monkeypatch):
    monkeypatch.setattr(spg.native, "library", lambda: None)
    layout, monitored = scene(np.full(8, 8.0), TARGETS)
    centring, targets, transfer = solvers(layout, monitored, TARGETS, (60, 60, 60), Polarity.BRIGHT)
    assert native_frame(centring, targets, transfer) is None
    assert not centring.attach_native(targets, transfer) and not centring.native
    centring.compute(frame_images(np.random.default_rng(1), TARGETS, np.zeros((8, 2))))
    assert targets.kernel_uv is None
    targets.solve(centring.uv)
    assert np.isfinite(targets.distance_sq).all()


class _Reflecting(SyntheticSource):
    """The scene with a saturated stray reflection (a 5 × 5 patch of 255) next to target
    ``k`` in camera ``c`` from grab ``start`` on (it merges into that window: its mass jumps)."""

    def __init__(self, c, k, start, **kw):
        super().__init__(CAMERAS, **kw)
        self._stray = (c, k, start)
        self._grab = 0

    def _render(self, c, cam, targets, i):
        image = super()._render(c, cam, targets, i)
        cs, k, start = self._stray
        if c == cs and i >= start:
            u, v = np.rint(cam.project_pixel(targets[k : k + 1])[0]).astype(int)
            image[v - 2 : v + 3, u + 2 : u + 7] = 255
        return image


def _monitor(source, frames):
    published = []
    summary = run_monitoring(
        GuardedRig(source),
        SpyInterlock(),
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=MonitoringSettings(max_frames=frames, frame_interval_s=INTERVAL_S),
        truth=source.truth,
        publish=published.append,
    )
    return summary, published


_SEQUENCES = {
    "sway": (lambda: SyntheticSource(CAMERAS, sway(0.3, 16), seed=11), 20),
    "patient movement": (
        lambda: SyntheticSource(CAMERAS, shift_by(np.array([2.5, 0.5, 0.5]), 10, 3)),
        20,
    ),
    "occlusion": (lambda: SyntheticSource(CAMERAS, script=Script(hide={12: (1, 3)})), 20),
    "one-camera slip": (  # after the consistency baseline: held on the ray residual
        lambda: SyntheticSource(CAMERAS, script=Script(offset_px={34: (1, 4, 0.0, 1.0)})),
        40,
    ),
    "edge": (lambda: SyntheticSource(CAMERAS, script=Script(offset_px={9: (0, 2, 7.0, 0.0)})), 20),
    "stray reflection": (lambda: _Reflecting(1, 5, 11), 20),
    "frozen camera": (lambda: SyntheticSource(CAMERAS, script=Script(freeze=frozenset({8}))), 20),
    "saturated": (lambda: SyntheticSource(CAMERAS, sway(0.3, 12), peak=400.0), 16),
}


@pytest.mark.parametrize("name", list(_SEQUENCES))
def test_the_loop_decides_every_frame_alike_on_both_kernels(library, monkeypatch, name):
    make, frames = _SEQUENCES[name]
    calls = []
    real_call = NativeFrame.__call__

    def counted(self, images):
        calls.append(1)
        return real_call(self, images)

    monkeypatch.setattr(NativeFrame, "__call__", counted)
    runs = []
    for loaded in (None, library):
        monkeypatch.setattr(spg.native, "library", lambda loaded=loaded: loaded)
        calls.clear()
        runs.append(_monitor(make(), frames))
        assert bool(calls) is (loaded is not None)  # which kernel ran
    (numpy_summary, numpy_frames), (native_summary, native_frames) = runs
    assert len(native_frames) == len(numpy_frames) > 0
    for a, b in zip(numpy_frames, native_frames, strict=True):
        assert (b.frame, b.camera_frame, b.permit_on, b.fault) == (
            a.frame,
            a.camera_frame,
            a.permit_on,
            a.fault,
        )
        np.testing.assert_allclose(
            [b.max_mm, b.tumour_mm, b.entry_mm], [a.max_mm, a.tumour_mm, a.entry_mm], rtol=1e-9
        )
        np.testing.assert_allclose(b.displacements_mm, a.displacements_mm, rtol=1e-9, atol=1e-12)
    for field in ("end", "reason", "fault", "frames", "beam_on_frames", "beam_off_frame"):
        assert getattr(native_summary, field) == getattr(numpy_summary, field), field
    assert [(e.frame, e.kind, e.message) for e in native_summary.events] == [
        (e.frame, e.kind, e.message) for e in numpy_summary.events
    ]
    assert [c.state for c in native_summary.permit_changes] == [
        c.state for c in numpy_summary.permit_changes
    ]
    expected = {
        "patient movement": Fault.TARGET_MOVED,
        "occlusion": Fault.TARGET_ABSENT,
        "one-camera slip": Fault.RAY_INCONSISTENT,
        "edge": Fault.TARGET_AT_EDGE,
        "stray reflection": Fault.TARGET_MOVED,
        "frozen camera": Fault.FRAME_FAULT,
    }
    assert numpy_summary.fault is expected.get(name)  # each sequence reaches its fault


class _Targets:
    """What the kernel reads of LinearisedIntersections, with random operators (a stress
    without cameras: any image sizes, targets absent from some cameras)."""

    def __init__(self, rng, R, K, n, slots):
        self.ray_slots = slots
        self.operators = rng.normal(0.0, 1.0, (K, 3 + 2 * n, 2 * n))
        self.stacked = np.zeros((K, 3 + 2 * n, 1))
        self.displacement = self.stacked[:, :3, 0]
        self.distance_sq = np.zeros(K)
        self.kernel_uv = None

    def __len__(self):
        return len(self.ray_slots)


def random_case(seed):
    """A random layout over cameras of different image sizes, its centring on both paths, its
    frames (noise, blank, saturated), the expected intersections by numpy."""
    rng = np.random.default_rng(seed)
    C = int(rng.integers(1, 5))
    shapes = tuple((int(rng.integers(24, 200)), int(rng.integers(24, 200))) for _ in range(C))
    K = int(rng.integers(3, 7))
    rays = []
    for c in range(C):
        h, w = shapes[c]
        for k in range(K):
            if rng.random() < 0.3:
                continue  # the target is not seen by this camera
            hx, hy = int(rng.integers(1, 11)), int(rng.integers(1, 11))
            u = rng.uniform(hx, w - 1 - hx) if rng.random() < 0.6 else [hx, w - 1 - hx][k % 2]
            v = rng.uniform(hy, h - 1 - hy) if rng.random() < 0.6 else [hy, h - 1 - hy][c % 2]
            zero = np.zeros(2)
            rays.append(
                RayWindow(c, k, np.array([u, v]), zero, zero, zero, np.array([hx, hy]), True)
            )
    if not rays:
        return None
    scales = tuple(
        (float(rng.uniform(0.005, 0.02)), float(rng.uniform(0.005, 0.02))) for _ in shapes
    )
    layout = WindowLayout(tuple(rays), shapes, scales, tuple(range(K)), ())
    try:
        thresholds = [int(t) for t in rng.integers(0, 256, C)]
        polarity = Polarity.BRIGHT if rng.random() < 0.5 else Polarity.DARK
        numpy_side = WindowCentring(layout, thresholds, polarity)
        native_side = WindowCentring(layout, thresholds, polarity)
    except InputError:  # an image smaller than the largest window's block
        return None
    R = len(numpy_side.rays)
    mine = [[i for i, r in enumerate(numpy_side.rays) if r.target == k] for k in range(K)]
    n = max(1, *(len(m) for m in mine))
    slots = np.full((K, n), R, dtype=np.intp)
    for k, m in enumerate(mine):
        slots[k, : len(m)] = m
    targets = _Targets(rng, R, K, n, slots)
    reference = rng.normal(0.0, 100.0, (K, 3))
    transfer = PointTransfer(reference, rng.normal(0.0, 50.0, (2, 3)))
    frames = []
    for kind in ("blobs", "blobs", "noise", "blank", "saturated", "sparse"):
        images = []
        for c, (h, w) in enumerate(shapes):
            if kind == "blobs":  # a blob off the ring of each window, nothing elsewhere
                image = np.full((h, w), 0 if polarity is Polarity.BRIGHT else 255, np.uint8)
                for ray in numpy_side.rays:
                    if ray.camera == c:
                        (u, v), (hx, hy) = np.rint(ray.predicted_px).astype(int), ray.half_px
                        du, dv = (int(rng.integers(-d + 1, d)) if d > 1 else 0 for d in (hx, hy))
                        image[v + dv, u + du] = rng.integers(0, 256)
                        image[v, u] = rng.integers(0, 256)
                images.append(image)
            elif kind == "blank":
                images.append(np.full((h, w), int(rng.integers(0, 256)), np.uint8))
            elif kind == "saturated":
                images.append(np.where(rng.random((h, w)) < 0.5, 255, 0).astype(np.uint8))
            elif kind == "sparse":
                images.append((rng.random((h, w)) < 0.02).astype(np.uint8) * 200)
            else:
                images.append(rng.integers(0, 256, (h, w), dtype=np.uint8))
        frames.append(images)
    return numpy_side, native_side, targets, transfer, frames


def check_random_case(lib, seed):
    case = random_case(seed)
    if case is None:
        return False
    numpy_side, native_side, targets, transfer, frames = case
    kernel = NativeFrame(native_side, cast(Any, targets), transfer, lib)
    for images in frames:
        numpy_side.compute(images)
        largest = kernel(images)
        np.testing.assert_array_equal(native_side.sums, numpy_side.sums)
        np.testing.assert_array_equal(native_side.uv, numpy_side.uv)
        x = numpy_side.uv.take(targets.ray_slots, axis=0).reshape(len(targets), -1, 1)
        y = targets.operators @ x
        np.testing.assert_array_equal(np.isnan(targets.stacked), np.isnan(y))
        np.testing.assert_allclose(targets.stacked, y, rtol=1e-12, atol=1e-12)
        d2 = (y[:, :3, 0] ** 2).sum(axis=1)
        assert (np.isnan(largest) and np.isnan(d2).any()) or largest == pytest.approx(
            d2.max(), rel=1e-12
        )
        if np.isfinite(d2).all():
            native_points = transfer.update(targets.displacement)  # the kernel's fit
            assert transfer.kernel_fit is None
            numpy_points = transfer.update(targets.displacement.copy())
            np.testing.assert_allclose(native_points, numpy_points, rtol=1e-9, atol=1e-9)
    return True


def test_random_layouts_over_cameras_of_different_sizes_equal_the_numpy_path(lib):
    assert sum(check_random_case(lib, seed) for seed in range(12)) >= 8
