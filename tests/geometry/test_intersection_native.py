"""The compiled intersection (src/spg/native/intersect.c) against the numpy reference path.

Both paths of :func:`spg.geometry.intersection.intersect` get the same inputs — seeded random
batches, Hypothesis-drawn ones, and the edge cases: two-ray points, near-parallel and parallel
rays, a point seen by one camera or none, NaN observations, no targets, lens distortion,
``max_iterations`` 0–3 and an a-priori σ — and must give the same statuses, counts and errors,
and values equal to rounding.  Where they may differ in the last bits: the numpy path projects
with BLAS products (fused multiply-adds), the compiled one with plain C; the condition numbers
come from LAPACK's ``eigvalsh`` and from Jacobi rotations, which agree to about
``eps·condition`` as any two eigensolvers do.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import spg.native as native
from spg.errors import InputError, ShapeError
from spg.geometry import intersection, intersection_kernel
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DLTCamera
from spg.geometry.intersection import Intersections, TargetStatus, intersect
from spg.geometry.intersection_kernel import NativeBatch
from spg.geometry.lsq import DEFAULT_MAX_CONDITION

CENTRES = (
    [0.0, 2121.0, 2121.0],
    [3000.0, 0.0, 0.0],
    [0.0, 100.0, -3000.0],
    [-2500.0, 1500.0, 500.0],
)
UPS = ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))


@pytest.fixture(scope="module")
def batch() -> NativeBatch:
    """The compiled kernel, bound even where SPG_NATIVE=0 disabled it for the rest of the suite."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SPG_NATIVE", "1")
        lib, state = native.load()
    assert lib is not None, state.reason
    return NativeBatch(lib)


def cameras(n: int, rng: np.random.Generator, distortion: float = 0.0) -> list:
    """``n`` cameras about 3 m from the isocentre; each distorted with probability ``distortion``
    (a plain one is a DLT camera half the time: ``distortion`` None, no undistort call)."""
    out: list = []
    for c in range(n):
        lens = BrownDistortion(k1=5e-3, p1=1e-4) if rng.random() < distortion else None
        cam = Camera(
            Interior(-13.0, 0.02, -0.01, lens), Exterior.look_at(CENTRES[c], [0, 0, 0], UPS[c])
        )
        out.append(DLTCamera.from_camera(cam) if lens is None and rng.random() < 0.5 else cam)
    return out


def both(
    cams: list, obs: np.ndarray, batch: NativeBatch, **kw: object
) -> tuple[Intersections, Intersections]:
    args = (
        kw.get("a_priori_sigma"),
        kw.get("max_iterations", 10),
        kw.get("tolerance", 1e-10),
        kw.get("max_condition", DEFAULT_MAX_CONDITION),
    )
    return intersection._intersect(cams, obs, *args, None), intersection._intersect(
        cams, obs, *args, batch
    )  # type: ignore[arg-type]


def assert_same(ref: Intersections, got: Intersections, a_priori: bool = False) -> None:
    """Same statuses and counts; values equal to rounding, amplified by each target's condition.

    Every quantity of a target carries rounding errors of about ``eps·condition`` relative; σ̂0
    (a root of summed differences of ~10 mm image coordinates) about 1e-15 mm absolute, which is
    a large relative error for a noise-free target, and so are its covariance and stds.
    """
    assert got.status == ref.status
    for name in ("rays", "dof", "iterations"):
        a, b = getattr(ref, name), getattr(got, name)
        assert b.dtype == a.dtype and b.shape == a.shape
        np.testing.assert_array_equal(b, a, err_msg=name)
    cond = np.where(np.isfinite(ref.condition), ref.condition, 1.0)
    rtol = 1e-9 + 1e-14 * cond  # (K,)
    # What σ̂0's 1e-12 mm does to σ̂0²·Qxx and to the stds (nothing with an a-priori σ).
    s = np.nan_to_num(ref.sigma0)
    q = np.nan_to_num(np.abs(ref.cofactor)).reshape(len(s), 9).max(axis=1, initial=0.0)
    var = 0.0 if a_priori else q * ((s + 1e-12) ** 2 - s**2)
    for name, atol in (
        ("points", 1e-10),  # mm
        ("cofactor", 0.0),
        ("sigma0", 1e-12),  # image mm
        ("covariance", var),
        ("std", 0.0 if a_priori else np.sqrt(q) * 1e-12),
        ("residuals", 1e-12),
    ):
        a, b = getattr(ref, name), getattr(got, name)
        assert b.dtype == a.dtype and b.shape == a.shape, name
        np.testing.assert_array_equal(np.isnan(b), np.isnan(a), err_msg=name)
        if name == "residuals":  # (C, K, 2): per target
            a, b = a.transpose(1, 0, 2), b.transpose(1, 0, 2)
        scale = (
            np.nan_to_num(np.abs(a))
            .reshape(len(a), a[0].size if len(a) else 0)
            .max(axis=1, initial=0.0)
        )
        tol = (rtol * scale + atol * (1 + 1e-5 * cond)).reshape((-1,) + (1,) * (a.ndim - 1))
        err = np.nan_to_num(np.abs(b - a))
        assert (err <= tol).all(), f"{name}: {err.max()} > {tol.min()}"
    finite = np.isfinite(ref.condition)
    np.testing.assert_array_equal(np.isnan(got.condition), np.isnan(ref.condition))
    np.testing.assert_array_equal(np.isinf(got.condition), np.isinf(ref.condition))
    np.testing.assert_allclose(
        got.condition[finite], ref.condition[finite], rtol=rtol.max(initial=0.0)
    )
    for name in ("points", "cofactor", "covariance", "std", "sigma0", "residuals", "condition"):
        assert not getattr(got, name).flags.writeable, name


@pytest.mark.parametrize("seed", range(12))
def test_seeded_batches_match_the_numpy_path(batch: NativeBatch, seed: int) -> None:
    rng = np.random.default_rng(seed)
    C, K = int(rng.integers(2, 5)), int(rng.integers(1, 50))
    cams = cameras(C, rng, distortion=0.4 if seed % 3 else 0.0)
    points = rng.uniform(-150.0, 150.0, (K, 3))
    obs = np.stack([c.project(points) for c in cams]) + rng.normal(
        0, 10 ** rng.uniform(-4, -1), (C, K, 2)
    )
    if seed % 2:
        obs[rng.random((C, K)) < 0.3] = np.nan  # unseen rays; one-ray and unseen targets
    sigma = 0.002 if seed % 4 == 3 else None
    for iterations in (10, 0, 1, 2, 3):
        ref, got = both(cams, obs, batch, max_iterations=iterations, a_priori_sigma=sigma)
        assert_same(ref, got, a_priori=sigma is not None)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_cameras=st.integers(2, 4),
    n_targets=st.integers(0, 12),
    unseen=st.floats(0.0, 0.7),
    noise=st.floats(0.0, 0.05),
)
def test_hypothesis_batches_match_the_numpy_path(
    batch: NativeBatch, seed: int, n_cameras: int, n_targets: int, unseen: float, noise: float
) -> None:
    rng = np.random.default_rng(seed)
    cams = cameras(n_cameras, rng, distortion=0.3)
    points = rng.uniform(-300.0, 300.0, (n_targets, 3))
    obs = np.stack([c.project(points) for c in cams]) + rng.normal(
        0, noise, (n_cameras, n_targets, 2)
    )
    obs[rng.random((n_cameras, n_targets)) < unseen] = np.nan
    assert_same(*both(cams, obs, batch))


def test_two_rays_one_ray_none_and_nan(batch: NativeBatch) -> None:
    rng = np.random.default_rng(3)
    cams = cameras(3, rng)
    points = rng.uniform(-150.0, 150.0, (5, 3))
    obs = np.stack([c.project(points) for c in cams]) + rng.normal(0, 1e-3, (3, 5, 2))
    obs[2, 1] = np.nan  # two rays
    obs[1:, 2] = np.nan  # one ray
    obs[:, 3] = np.nan  # not seen
    ref, got = both(cams, obs, batch)
    assert_same(ref, got)
    assert got.status[:4] == (
        TargetStatus.INTERSECTED,
        TargetStatus.INTERSECTED,
        TargetStatus.ONE_RAY,
        TargetStatus.NOT_SEEN,
    )
    assert got.rays.tolist() == [3, 2, 1, 0, 3] and got.dof.tolist() == [3, 1, 0, 0, 3]
    assert np.isnan(got.residuals[2, 1]).all() and np.isfinite(got.residuals[:2, 1]).all()
    assert np.isnan(got.points[2:4]).all() and np.isnan(got.condition[2:4]).all()
    # Every target seen by fewer than two cameras: nothing is solved.
    obs[1:, :] = np.nan
    assert_same(*both(cams, obs, batch))


def test_near_parallel_and_parallel_rays(batch: NativeBatch) -> None:
    # Two cameras 3 m from the points, looking along −Z from ever closer stations: the
    # condition grows as the baseline shrinks until the rays no longer fix the point.
    points = np.array([[0.0, 0.0, 0.0], [10.0, -20.0, 30.0]])
    seen_conditions = []
    for half_base in (500.0, 5.0, 0.05, 1e-4, 0.0):
        cams = [
            Camera(Interior(c=-13.0), Exterior.look_at([x, 0.0, 3000.0], [0.0, 0.0, 0.0]))
            for x in (-half_base, half_base)
        ]
        obs = np.stack([c.project(points) for c in cams])
        obs += np.random.default_rng(5).normal(0, 1e-4, obs.shape)
        ref, got = both(cams, obs, batch)
        assert_same(ref, got)
        seen_conditions.append(float(got.condition[1]))
    assert seen_conditions == sorted(seen_conditions)
    assert 1e7 < seen_conditions[3] < 1e12  # 0.2 mm apart at 3 m: near-parallel, intersected
    assert got.status == (TargetStatus.DEGENERATE,) * 2  # parallel
    # Rays 10 mm apart at 3 m judged against a threshold just below their condition number.
    cams = [
        Camera(Interior(c=-13.0), Exterior.look_at([x, 0.0, 3000.0], [0.0, 0.0, 0.0]))
        for x in (-5.0, 5.0)
    ]
    obs = np.stack([c.project(points) for c in cams])
    condition = float(both(cams, obs, batch)[1].condition[0])
    ref, got = both(cams, obs, batch, max_condition=condition * (1 - 1e-6))
    assert_same(ref, got)
    assert got.status[0] is TargetStatus.DEGENERATE


def test_rays_along_one_line_are_degenerate_on_both_paths(batch: NativeBatch) -> None:
    cams = [
        Camera(Interior(c=-13.0), Exterior.look_at([-3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
        Camera(Interior(c=-13.0), Exterior.look_at([3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
    ]
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 200.0, 100.0]])
    ref, got = both(cams, np.stack([c.project(pts) for c in cams]), batch)
    assert_same(ref, got)
    assert got.status == (TargetStatus.DEGENERATE, TargetStatus.INTERSECTED)


def test_no_targets(batch: NativeBatch) -> None:
    cams = cameras(3, np.random.default_rng(0))
    ref, got = both(cams, np.zeros((3, 0, 2)), batch)
    assert_same(ref, got)
    assert len(got) == 0 and got.points.shape == (0, 3) and got.residuals.shape == (3, 0, 2)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((2, 4, 2)),
        np.zeros((3, 4, 3)),
        np.array([[[np.inf, 0.0]]] * 3),
        np.array([[[np.nan, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]]]),
    ],
)
def test_the_same_errors(batch: NativeBatch, bad: np.ndarray) -> None:
    cams = cameras(3, np.random.default_rng(0))
    messages = []
    for kernel in (None, batch):
        with pytest.raises(ShapeError) as error:
            intersection._intersect(cams, bad, None, 10, 1e-10, DEFAULT_MAX_CONDITION, kernel)
        messages.append(str(error.value))
    assert messages[0] == messages[1]
    obs = np.stack([c.project(np.zeros((1, 3))) for c in cams])
    for kernel in (None, batch):
        with pytest.raises(InputError, match="a_priori_sigma"):
            intersection._intersect(cams, obs, -1.0, 10, 1e-10, 1e12, kernel)
        with pytest.raises(TypeError, match="'float' object cannot be interpreted as an integer"):
            intersection._intersect(cams, obs, None, 10.0, 1e-10, 1e12, kernel)  # type: ignore[arg-type]
    # Negative and huge iteration limits: none, and as many as needed.
    for limit in (-3, 2**80):
        assert_same(*both(cams, obs, batch, max_iterations=limit))


def test_intersect_runs_the_native_kernel_when_loaded(
    batch: NativeBatch, monkeypatch: pytest.MonkeyPatch
) -> None:
    cams = cameras(3, np.random.default_rng(1))
    obs = np.stack([c.project(np.zeros((1, 3))) for c in cams])

    def no_numpy(*args: object) -> None:
        raise AssertionError("the numpy kernel ran")

    monkeypatch.setattr(intersection, "native_batch", lambda: batch)
    monkeypatch.setattr(intersection, "_solve", no_numpy)
    assert intersect(cams, obs).intersected.all()
    # Without the library the numpy path runs (and gives the same result).
    monkeypatch.undo()
    monkeypatch.setattr(native, "library", lambda: None)
    monkeypatch.setattr(intersection, "_intersect_native", no_numpy)
    assert intersection_kernel.native_batch() is None
    np.testing.assert_allclose(intersect(cams, obs).points, 0.0, atol=1e-9)


def test_the_binding_refuses_arrays_it_would_misread(batch: NativeBatch) -> None:
    P = np.zeros((3, 3, 4))
    ideal = np.zeros((3, 5, 2))
    seen = np.ones((3, 5), dtype=bool)
    with pytest.raises(ShapeError, match="P must be a C-contiguous float64 array of shape"):
        batch(P[:2], ideal, seen, 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"P must be .* float64"):
        batch(P.astype(np.float32), ideal, seen, 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"ideal must be .*\(not C-contiguous\)"):
        batch(P, np.zeros((3, 2, 5)).transpose(0, 2, 1), seen, 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"seen must be .* bool"):
        batch(P, ideal, seen.astype(np.uint8), 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"seen must be .* shape \(3, 5\)"):
        batch(P, ideal, seen[:, :4], 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match="at least 2 cameras"):
        batch(P[:1], ideal[:1], None, 10, 1e-10, 1e12, None)


def _unaligned(shape: tuple[int, ...]) -> np.ndarray:
    """A C-contiguous float64 array one byte off its alignment (a view into a byte buffer)."""
    raw = np.zeros(8 * int(np.prod(shape)) + 1, np.uint8)
    out = np.frombuffer(raw.data, dtype=np.float64, offset=1).reshape(shape)
    assert out.flags.c_contiguous and not out.flags.aligned
    return out


def test_the_binding_refuses_misaligned_and_malformed_arrays(batch: NativeBatch) -> None:
    # C reads a misaligned double* with undefined behaviour (UBSan stops there); numpy makes
    # such arrays from any byte buffer at an odd offset, C-contiguous all the same.
    ideal = np.zeros((3, 5, 2))
    with pytest.raises(ShapeError, match=r"P must be .*\(not aligned\)"):
        batch(_unaligned((3, 3, 4)), ideal, None, 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"ideal must be .*\(not aligned\)"):
        batch(np.zeros((3, 3, 4)), _unaligned((3, 5, 2)), None, 10, 1e-10, 1e12, None)
    with pytest.raises(ShapeError, match=r"ideal must be .* of shape \(C, K, 2\)"):
        batch(np.zeros((3, 3, 4)), np.zeros(6), None, 10, 1e-10, 1e12, None)


def test_a_result_kept_across_calls_never_changes(batch: NativeBatch) -> None:
    # Each call packs its results into a buffer of its own (no per-thread buffer is reused):
    # a caller holding a frame's intersections sees them unchanged after the next frames.
    rng = np.random.default_rng(3)
    cams = cameras(3, rng)
    first = intersection._intersect(
        cams, np.stack([c.project(rng.normal(0, 50, (4, 3))) for c in cams]),
        None, 10, 1e-10, DEFAULT_MAX_CONDITION, batch,
    )  # fmt: skip
    kept = {name: getattr(first, name).copy() for name in ("points", "covariance", "residuals")}
    for _ in range(3):
        intersection._intersect(
            cams, np.stack([c.project(rng.normal(0, 50, (4, 3))) for c in cams]),
            None, 10, 1e-10, DEFAULT_MAX_CONDITION, batch,
        )  # fmt: skip
    for name, value in kept.items():
        np.testing.assert_array_equal(getattr(first, name), value, err_msg=name)
        with pytest.raises(ValueError, match="read-only"):
            getattr(first, name)[...] = 0.0
