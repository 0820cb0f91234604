"""Self-calibrating bundle adjustment (§2.2-2.2.2): truth recovery, statistics, datum defects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.model import INTERIOR_NAMES, AdditionalParameters
from spg.geometry.bundle.problem import (
    BundleCamera,
    BundleImage,
    BundleOptions,
    BundleProblem,
    ObservationSet,
    PointSet,
    SnoopingTest,
)
from spg.geometry.bundle.synthesis import synthetic_network
from spg.geometry.camera import Exterior

BROWN_TRUTH = dict(xp=0.08, yp=-0.05, k1=1.2e-4, k2=-2e-7, p1=2e-5, p2=-1e-5)


def _with_points(problem: BundleProblem, **kw) -> BundleProblem:
    p = problem.points
    args = dict(names=p.names, xyz=p.xyz, fixed=p.fixed, std=p.std)
    args.update(kw)
    return problem.replace(points=PointSet(**args))


def _ext_rows(result):
    return np.array(
        [[e.Xc, e.Yc, e.Zc, e.omega, e.kappa, e.phi] for e in (im.exterior for im in result.images)]
    )


# --- truth recovery ---------------------------------------------------------------------------


def test_noise_free_network_is_recovered_exactly():
    net = synthetic_network(np.random.default_rng(0), n_points=40, n_images=6)
    res = adjust_bundle(net.problem)
    assert res.converged
    np.testing.assert_allclose(res.points.xyz, net.points, atol=1e-8)
    np.testing.assert_allclose(_ext_rows(res)[:, :3], net.exterior[:, :3], atol=1e-7)
    np.testing.assert_allclose(_ext_rows(res)[:, 3:], net.exterior[:, 3:], atol=1e-11)
    assert res.sigma0 < 1e-10
    assert res.dof == 2 * len(net.problem.observations) - 6 * 6 - 3 * 36
    assert res.cost_history[0] > res.cost_history[-1]


@pytest.mark.parametrize(
    ("model", "affinity", "truth"),
    [
        (AdditionalParameters.BROWN, False, dict(BROWN_TRUTH, k3=3e-10)),
        (AdditionalParameters.EL_HAKIM, False, dict(xp=0.05, a1=4e-4, a2=1e-4, a4=8e-5, a7=3e-4)),
        (AdditionalParameters.BROWN, True, dict(BROWN_TRUTH, b1=5e-4, b2=-3e-4)),
    ],
)
def test_self_calibration_recovers_additional_parameters(model, affinity, truth):
    free = ("c", "xp", "yp", *truth)
    net = synthetic_network(
        np.random.default_rng(1), n_points=80, n_images=8, model=model, affinity=affinity,
        truth=truth, free_interior=free,
    )  # fmt: skip
    # Start from an ideal lens: the additional parameters must be found, not given.
    cam = net.problem.cameras[0]
    start = {n: (v if n == "c" else 0.0) for n, v in cam.values.items()}
    start["c"] = -24.8
    problem = dataclasses.replace(net.problem, cameras=(dataclasses.replace(cam, values=start),))
    res = adjust_bundle(problem)
    assert res.converged, res.reason
    got = res.cameras[0].values
    assert got["c"] == pytest.approx(net.interior[0], abs=1e-9)
    for name, value in truth.items():
        assert got[name] == pytest.approx(value, rel=1e-6, abs=1e-15), name
    np.testing.assert_allclose(res.points.xyz, net.points, atol=1e-7)


def test_noisy_network_sigma0_and_coverage_of_standard_deviations():
    sigma = 0.002
    net = synthetic_network(
        np.random.default_rng(7), n_points=120, n_images=8, noise=sigma,
        model=AdditionalParameters.BROWN, truth=BROWN_TRUTH,
        free_interior=("c", "xp", "yp", "k1", "k2", "p1", "p2"),
    )  # fmt: skip
    res = adjust_bundle(net.problem, BundleOptions(image_std=sigma))
    assert res.converged
    assert res.sigma0 == pytest.approx(sigma, rel=0.08)
    free = ~res.points.fixed
    z = (res.points.xyz - net.points)[free] / res.points.std[free]
    assert 0.88 <= np.mean(np.abs(z) < 1.96) <= 0.995
    assert 0.7 <= np.mean(z**2) <= 1.35
    # Redundancy numbers add up to the degrees of freedom.
    assert np.sum(res.redundancy) + res.prior_redundancy == pytest.approx(res.dof, rel=1e-8)
    assert np.all((res.redundancy >= 0) & (res.redundancy <= 1))
    # Error ellipsoids: the axes' squares are the covariance eigenvalues, largest first.
    k = int(np.flatnonzero(free.all(axis=1))[0])
    np.testing.assert_allclose(
        np.sort(res.points.axes[k] ** 2), np.linalg.eigvalsh(res.points.covariance[k]), rtol=1e-10
    )
    assert res.points.axes[k][0] >= res.points.axes[k][2]
    # Correlation matrices are proper.
    for im in res.images:
        np.testing.assert_allclose(np.diag(im.correlation), 1.0)
        assert np.all(np.abs(im.correlation) <= 1 + 1e-12)
    assert len(res.suspects) <= 8  # about 2 false alarms expected at α0 = 0.001 on 1920 tests


def _dense_statistics(res, options):  # type: ignore[no-untyped-def]
    """Redundancy, w and Q of the full design matrix at the result's estimate."""
    import spg.geometry.bundle.adjust as bundle_mod
    from spg.geometry.bundle.layout import Layout
    from spg.geometry.snooping import snoop

    layout = Layout(res.problem, options)
    state = layout.initial_state()
    state.exterior[:] = _ext_rows(res)
    state.points[:] = res.points.xyz[layout.active]
    _, lin = bundle_mod._residuals(layout, state, jacobian=True)
    n = len(layout.order)
    C = layout.n_camera
    A = np.zeros((2 * n, C + 1 + 3 * len(layout.active)))
    for o in range(n):
        for r in range(2):
            np.add.at(A[2 * o + r], layout.G[o], lin.Jc[o, r])
            A[2 * o + r, C + 1 + 3 * layout.obs_point[o] + np.arange(3)] = lin.Jp[o, r]
    keep = np.flatnonzero(np.any(A != 0, axis=0))
    keep = keep[keep != C]
    A = A[:, keep]
    dense = snoop(A, lin.e_w.ravel(), None, res.sigma0, alpha=0.001)
    return layout, dense, np.linalg.inv(A.T @ A), list(keep)


def test_statistics_from_the_last_normals_match_those_at_the_estimate():
    """After a converged last step the cofactors come from the normals of the estimate before it.

    They differ from a fresh linearisation at the returned estimate only by the effect of that
    last correction (vTPv moved by less than the threshold): far below any figure reported.
    """
    sigma = 0.002
    net = synthetic_network(np.random.default_rng(3), n_points=14, n_images=4, noise=sigma)
    options = BundleOptions(image_std=sigma)
    res = adjust_bundle(net.problem, options)
    assert res.converged and "relative decrease" in res.reason
    layout, dense, _, _ = _dense_statistics(res, options)
    np.testing.assert_allclose(res.redundancy[layout.order].ravel(), dense.redundancy, atol=1e-6)
    np.testing.assert_allclose(res.standardized[layout.order].ravel(), dense.w, rtol=1e-5)


def test_partitioned_statistics_equal_the_dense_solution():
    """Q from Eq. 2.37-2.41 equals the inverse of the full normal matrix (small problem).

    Iterated until no step lowers vTPv, so the statistics come from the normals at the estimate.
    """
    sigma = 0.002
    net = synthetic_network(np.random.default_rng(3), n_points=14, n_images=4, noise=sigma)
    options = BundleOptions(image_std=sigma, threshold=1e-15)
    res = adjust_bundle(net.problem, options)
    assert "relative decrease" not in res.reason
    layout, dense, Q, keep = _dense_statistics(res, options)
    C = layout.n_camera
    r_part = res.redundancy[layout.order].ravel()
    np.testing.assert_allclose(r_part, dense.redundancy, atol=1e-9)
    w_part = res.standardized[layout.order].ravel()
    np.testing.assert_allclose(w_part, dense.w, atol=1e-7)
    k = 5  # a free point (the first four are control)
    cols = [list(keep).index(C + 1 + 3 * k + j) for j in range(3)]
    np.testing.assert_allclose(
        res.points.covariance[layout.active[k]], res.sigma0**2 * Q[np.ix_(cols, cols)], rtol=1e-7
    )


def test_data_snooping_finds_a_gross_error():
    sigma = 0.001
    net = synthetic_network(np.random.default_rng(11), n_points=50, n_images=6, noise=sigma)
    obs = net.problem.observations
    xy = np.array(obs.xy)
    xy[17, 1] += 0.02  # a 20σ blunder
    problem = dataclasses.replace(
        net.problem, observations=ObservationSet(obs.image, obs.point, xy)
    )
    for test in SnoopingTest:
        res = adjust_bundle(problem, BundleOptions(image_std=sigma, snooping=test))
        top = res.suspects[0]
        assert top.image == problem.images[obs.image[17]].name
        assert top.point == problem.points.names[obs.point[17]]
        assert top.coordinate == "y"
        assert abs(top.w) > res.critical
    assert "Baarda" in res.test


# --- provisional values and damping ------------------------------------------------------------


def test_provisional_values_by_resection_and_intersection():
    net = synthetic_network(np.random.default_rng(4), n_points=30, n_images=5, n_control=8)
    p = net.problem
    images = tuple(dataclasses.replace(im, exterior=None) for im in p.images)
    xyz = np.array(p.points.xyz)
    xyz[8:] = np.nan
    problem = _with_points(p.replace(images=images), xyz=xyz)
    res = adjust_bundle(problem)
    assert res.converged
    np.testing.assert_allclose(res.points.xyz, net.points, atol=1e-8)
    assert not np.isnan(res.problem.points.xyz).any()


def test_missing_provisional_values_are_named():
    net = synthetic_network(np.random.default_rng(4), n_points=12, n_images=4, n_control=3)
    p = net.problem
    images = (*(dataclasses.replace(im, exterior=None) for im in p.images[:3]), p.images[3])
    xyz = np.array(p.points.xyz)
    xyz[3:] = np.nan
    with pytest.raises(DegenerateGeometry, match="img1, img2, img3 see fewer than 4") as err:
        adjust_bundle(_with_points(p.replace(images=images), xyz=xyz))
    assert "P4" in str(err.value) and "fewer than two oriented images" in str(err.value)


def test_levenberg_marquardt_converges_from_poor_provisional_values():
    net = synthetic_network(
        np.random.default_rng(5), n_points=40, n_images=6, perturb=(60.0, 400.0, 0.25)
    )
    res = adjust_bundle(net.problem)
    assert res.converged
    np.testing.assert_allclose(res.points.xyz, net.points, atol=1e-7)
    assert all(b <= a for a, b in zip(res.cost_history, res.cost_history[1:], strict=False))


def test_a_camera_at_gimbal_lock_converges():
    """κ = 90°: the image's x' axis is parallel to object Z (incremental rotations)."""
    net = synthetic_network(np.random.default_rng(6), n_points=30, n_images=5)
    p = net.problem
    e = Exterior.look_at([3000.0, 0.0, 0.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    assert abs(abs(e.kappa) - np.pi / 2) < 1e-9
    # Re-observe the points from the new image and add them.
    from spg.geometry.camera import Camera, Interior

    cam = Camera(Interior(c=-25.0), e)
    xy_new = cam.project(net.points)
    obs = p.observations
    extra = BundleImage(
        "side", "cam", Exterior(e.Xc + 30, e.Yc - 20, e.Zc, e.omega, e.kappa + 0.01, e.phi)
    )
    problem = BundleProblem(
        p.cameras,
        (*p.images, extra),
        p.points,
        ObservationSet(
            np.concatenate([obs.image, np.full(len(net.points), len(p.images))]),
            np.concatenate([obs.point, np.arange(len(net.points))]),
            np.vstack([obs.xy, xy_new]),
        ),
    )
    res = adjust_bundle(problem)
    assert res.converged
    side = res.image("side").exterior
    np.testing.assert_allclose(side.rotation, e.rotation, atol=1e-10)
    np.testing.assert_allclose(side.centre, e.centre, atol=1e-6)


def test_max_iterations_reports_no_convergence():
    net = synthetic_network(
        np.random.default_rng(5), n_points=20, n_images=4, perturb=(30, 200, 0.1)
    )
    res = adjust_bundle(net.problem, BundleOptions(max_iterations=1))
    assert not res.converged
    assert "max_iterations" in res.reason


def test_without_covariance_only_estimates_are_given():
    net = synthetic_network(np.random.default_rng(8), n_points=20, n_images=4, noise=0.001)
    res = adjust_bundle(net.problem, BundleOptions(covariance=False))
    assert res.converged and np.isfinite(res.sigma0)
    assert np.isnan(res.points.std[-1]).all()
    assert res.suspects == ()


# --- control and weights ------------------------------------------------------------------------


def test_minimum_control_two_full_points_and_one_height():
    net = synthetic_network(np.random.default_rng(9), n_points=30, n_images=6, n_control=0)
    fixed = np.zeros((30, 3), dtype=bool)
    fixed[0] = fixed[1] = True
    fixed[2, 2] = True  # one partial control coordinate (§2.2 (iii))
    xyz = np.array(net.problem.points.xyz)
    xyz[:3] = net.points[:3]
    res = adjust_bundle(_with_points(net.problem, xyz=xyz, fixed=fixed))
    assert res.converged
    np.testing.assert_allclose(res.points.xyz, net.points, atol=1e-7)
    assert res.points.std[2, 2] == 0.0 and res.points.std[2, 0] >= 0.0


def test_weighted_control_and_weighted_exterior():
    sigma = 0.001
    net = synthetic_network(
        np.random.default_rng(10), n_points=40, n_images=6, noise=sigma, n_control=0
    )
    std = np.full((40, 3), np.nan)
    std[:6] = 0.05
    xyz = np.array(net.problem.points.xyz)
    xyz[:6] = net.points[:6]
    p = _with_points(net.problem, xyz=xyz, std=std)
    im0 = p.images[0]
    e = Exterior(*net.exterior[0])
    images = (dataclasses.replace(im0, exterior=e, std={"Xc": 0.5}, fixed={"Yc"}), *p.images[1:])
    res = adjust_bundle(p.replace(images=images), BundleOptions(image_std=sigma))
    assert res.converged
    assert np.all(res.points.std[:6] < 0.05)
    assert 0 < res.image("img1").std["Xc"] < 0.5
    assert res.image("img1").std["Yc"] == 0.0
    assert "Yc" not in res.image("img1").correlation_names
    assert np.sum(res.redundancy) + res.prior_redundancy == pytest.approx(res.dof, rel=1e-8)


def test_unobserved_fixed_point_is_reported_unchanged():
    net = synthetic_network(np.random.default_rng(12), n_points=20, n_images=4)
    p = net.problem
    names = (*p.points.names, "far")
    xyz = np.vstack([p.points.xyz, [[1e4, 0, 0]]])
    fixed = np.vstack([p.points.fixed, [[True] * 3]])
    res = adjust_bundle(p.replace(points=PointSet(names, xyz, fixed)))
    k = res.points.index("far")
    np.testing.assert_array_equal(res.points.xyz[k], [1e4, 0, 0])
    assert res.points.rays[k] == 0 and np.all(res.points.std[k] == 0)


def test_result_camera_reproduces_the_observations():
    net = synthetic_network(
        np.random.default_rng(13), n_points=40, n_images=6, model=AdditionalParameters.BROWN,
        truth=BROWN_TRUTH, free_interior=("c", "xp", "yp", "k1", "k2", "p1", "p2"),
    )  # fmt: skip
    res = adjust_bundle(net.problem)
    obs = net.problem.observations
    k = obs.image == 2
    cam = res.camera("img3")
    np.testing.assert_allclose(cam.project(res.points.xyz[obs.point[k]]), obs.xy[k], atol=1e-9)


def test_result_camera_refuses_el_hakim():
    net = synthetic_network(
        np.random.default_rng(14), n_points=30, n_images=5, model=AdditionalParameters.EL_HAKIM
    )
    res = adjust_bundle(net.problem)
    with pytest.raises(InputError, match="Brown"):
        res.camera("img1")
    with pytest.raises(InputError):
        res.image("nope")


# --- datum defects and degenerate geometry -----------------------------------------------


def test_free_network_reports_all_seven_datum_elements():
    net = synthetic_network(np.random.default_rng(15), n_points=25, n_images=5, n_control=0)
    with pytest.raises(DegenerateGeometry) as err:
        adjust_bundle(net.problem)
    msg = str(err.value)
    assert "datum defect" in msg and "7 of the 7" in msg
    for element in ("translation in X", "rotation about Y", "scale"):
        assert element in msg
    assert "Traceback" not in msg


def test_two_control_points_leave_the_rotation_about_their_line():
    net = synthetic_network(np.random.default_rng(16), n_points=25, n_images=5, n_control=2)
    with pytest.raises(DegenerateGeometry, match="1 of the 7 datum elements"):
        adjust_bundle(net.problem)


def test_a_point_on_one_ray_is_named():
    net = synthetic_network(np.random.default_rng(17), n_points=20, n_images=4)
    p = net.problem
    obs = p.observations
    drop = np.flatnonzero(obs.point == 10)[1:]
    keep = np.setdiff1d(np.arange(len(obs)), drop)
    problem = dataclasses.replace(
        p, observations=ObservationSet(obs.image[keep], obs.point[keep], obs.xy[keep])
    )
    with pytest.raises(DegenerateGeometry, match=r"P11.*only one image"):
        adjust_bundle(problem)


def test_an_image_with_too_few_points_is_named():
    net = synthetic_network(np.random.default_rng(18), n_points=20, n_images=4)
    p = net.problem
    obs = p.observations
    drop = np.flatnonzero(obs.image == 1)[2:]
    keep = np.setdiff1d(np.arange(len(obs)), drop)
    problem = dataclasses.replace(
        p, observations=ObservationSet(obs.image[keep], obs.point[keep], obs.xy[keep])
    )
    with pytest.raises(DegenerateGeometry, match=r"img2 \(2 observations"):
        adjust_bundle(problem)


def test_principal_distance_inseparable_from_height_is_named():
    """A flat object seen only in parallel (nadir) images: c and the heights are one unknown."""
    rng = np.random.default_rng(19)
    g = np.linspace(-300, 300, 5)
    pts = np.array([[x, y, 0.0] for x in g for y in g]) + rng.normal(0, 1, (25, 3)) * [1, 1, 0]
    images, rows = [], []
    from spg.geometry.camera import Camera, Interior

    for j, (x, y) in enumerate([(-200, 0), (200, 0), (0, 250)]):
        e = Exterior(float(x), float(y), 2000.0, 0.0, 0.0, 0.0)
        images.append(BundleImage(f"n{j}", "cam", e))
        xy = Camera(Interior(c=-25.0), e).project(pts)
        rows += [(j, i, *xy[i]) for i in range(len(pts))]
    r = np.array(rows)
    fixed = np.zeros((25, 3), dtype=bool)
    fixed[[0, 4, 20, 24]] = True
    problem = BundleProblem(
        (BundleCamera("cam", {"c": -25.0, "xp": 0.0, "yp": 0.0}, fixed={"xp", "yp"}),),
        tuple(images),
        PointSet([f"G{i}" for i in range(25)], pts, fixed),
        ObservationSet(r[:, 0], r[:, 1], r[:, 2:]),
    )
    with pytest.raises(DegenerateGeometry, match="not determined") as err:
        adjust_bundle(problem)
    assert "camera cam c" in str(err.value) and "Zc" in str(err.value)


def test_unobserved_free_point_is_an_error():
    net = synthetic_network(np.random.default_rng(20), n_points=20, n_images=4)
    p = net.problem
    names = (*p.points.names, "lost")
    xyz = np.vstack([p.points.xyz, [[1.0, 2.0, 3.0]]])
    with pytest.raises(DegenerateGeometry, match=r"lost.*not observed"):
        adjust_bundle(p.replace(points=PointSet(names, xyz)))


# --- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(values={"c": -10.0, "k1": 1.0}), "do not belong"),
        (dict(values={"xp": 0.0}), "principal distance"),
        (dict(values={"c": 0.0}), "principal distance"),
        (dict(values={"c": -10.0}, fixed={"zz"}), "unknown parameter"),
        (dict(values={"c": -10.0}, fixed={"c"}, std={"c": 0.1}), "both fixed and weighted"),
        (dict(values={"c": -10.0}, std={"xp": -1.0}), "positive"),
        (dict(values={"c": -10.0}, model=AdditionalParameters.EL_HAKIM, affinity=True), "El-Hakim"),
        (dict(values={"c": float("nan")}), "principal distance"),
    ],
)
def test_bad_camera(kwargs, match):
    with pytest.raises(InputError, match=match):
        BundleCamera("cam", **kwargs)


def test_bad_images_points_observations_and_options():
    with pytest.raises(InputError, match="need values"):
        BundleImage("i", "cam", None, fixed={"Xc"})
    with pytest.raises(InputError, match="unknown parameter"):
        BundleImage("i", "cam", Exterior(0, 0, 0, 0, 0, 0), fixed={"X"})
    with pytest.raises(InputError, match="all three"):
        PointSet(["a"], [[1.0, np.nan, 2.0]])
    with pytest.raises(InputError, match="duplicate point"):
        PointSet(["a", "a"], np.zeros((2, 3)))
    with pytest.raises(InputError, match="both fixed and weighted"):
        PointSet(["a"], np.zeros((1, 3)), [[True, False, False]], [[0.1, np.nan, np.nan]])
    with pytest.raises(InputError, match="needs a value"):
        PointSet(["a"], np.full((1, 3), np.nan), [[True, True, True]])
    with pytest.raises(InputError, match="positive"):
        PointSet(["a"], np.zeros((1, 3)), std=[[0.0, np.nan, np.nan]])
    with pytest.raises(InputError, match="same length"):
        ObservationSet([0, 1], [0], np.zeros((2, 2)))
    with pytest.raises(InputError, match="positive"):
        ObservationSet([0], [0], np.zeros((1, 2)), std=[[-1.0, 1.0]])
    for bad in (dict(max_iterations=0), dict(threshold=0.0), dict(image_std=-1.0), dict(alpha=1.5)):
        with pytest.raises(InputError):
            BundleOptions(**bad)
    cam = BundleCamera("cam", {"c": -10.0})
    im = BundleImage("i", "cam", Exterior(0, 0, 0, 0, 0, 0))
    pts = PointSet(["a", "b"], np.zeros((2, 3)))
    with pytest.raises(InputError, match="no camera named"):
        BundleProblem((cam,), (BundleImage("i", "other"),), pts, ObservationSet([0], [0], [[0, 0]]))
    with pytest.raises(InputError, match="more than once"):
        BundleProblem((cam,), (im,), pts, ObservationSet([0, 0], [1, 1], np.zeros((2, 2))))
    with pytest.raises(InputError, match="out of range"):
        BundleProblem((cam,), (im,), pts, ObservationSet([0], [5], np.zeros((1, 2))))
    with pytest.raises(InputError, match="duplicate image"):
        BundleProblem((cam,), (im, im), pts, ObservationSet([0], [0], np.zeros((1, 2))))
    with pytest.raises(InputError, match="no observations"):
        BundleProblem((cam,), (im,), pts, ObservationSet([], [], np.zeros((0, 2))))
    assert INTERIOR_NAMES[0] == "c"


def test_fixed_cameras_reduce_to_intersection():
    """No camera-side unknowns: the bundle is a multi-ray intersection of every point."""
    sigma = 0.001
    net = synthetic_network(np.random.default_rng(21), n_points=15, n_images=4, noise=sigma)
    p = net.problem
    images = tuple(
        dataclasses.replace(im, exterior=Exterior(*net.exterior[j]), fixed=frozenset(
            {"Xc", "Yc", "Zc", "omega", "kappa", "phi"}))
        for j, im in enumerate(p.images)
    )  # fmt: skip
    res = adjust_bundle(p.replace(images=images), BundleOptions(image_std=sigma))
    assert res.converged and res.condition == 1.0
    assert res.dof == 2 * len(p.observations) - 3 * 11
    free = ~res.points.fixed
    z = (res.points.xyz - net.points)[free] / res.points.std[free]
    assert np.all(np.abs(z) < 4.5)
    assert all(im.correlation.size == 0 for im in res.images)
