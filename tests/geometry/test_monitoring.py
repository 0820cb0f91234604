"""Monitoring geometry: the linearised intersection agrees with the full least-squares
intersection, and the closed-form point transfer with the similarity transform (§8.5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DLTCamera
from spg.geometry.intersection import intersect
from spg.geometry.monitoring import LinearisedIntersections, PointTransfer
from spg.geometry.similarity import ScaleMode, similarity_closed_form
from spg.geometry.windows import plan_windows
from tests.workflow.test_monitoring_scene import ENTRY, IDS, NAMES, TARGETS, TUMOUR, make_cameras

DISTORTED = make_cameras(BrownDistortion(k1=-2e-4, p1=1e-5))
LAYOUT = plan_windows(DISTORTED, NAMES, TARGETS, np.full(8, 8.0), 2.0, target_names=IDS)
RAYS = LAYOUT.usable_rays()
LINEAR = LinearisedIntersections(DISTORTED, TARGETS, RAYS, LAYOUT.monitored)

vectors = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)


def moments_for(points):
    """Exact moments of every ray for targets at ``points`` (observed, distorted image mm)."""
    out = []
    for ray in RAYS:
        xy = DISTORTED[ray.camera].project(points[ray.target][None])[0]
        r = xy - ray.predicted_mm
        out.append([1.0, float(r[0]), float(r[1]), 0.0])
    return out


@settings(max_examples=40, deadline=None)
@given(direction=vectors, length=st.floats(0.0, 6.0))
def test_one_step_from_the_desired_position_is_the_intersection(direction, length):
    d = np.asarray(direction) / np.linalg.norm(direction) * length
    moved = TARGETS + d
    moments = moments_for(moved)
    obs = np.full((3, len(TARGETS), 2), np.nan)
    for ray in RAYS:
        obs[ray.camera, ray.target] = DISTORTED[ray.camera].project(moved[ray.target][None])[0]
    full = intersect(DISTORTED, obs).points
    for n, k in enumerate(LINEAR.targets):
        assert LINEAR.locate(n, moments) == -1
        step = np.array([LINEAR.dx, LINEAR.dy, LINEAR.dz])
        # The error of one step grows with its square: ~1 µm at the 2 mm tolerance (from 2.5 m),
        # two orders below the centring noise; 18 µm at 3× the tolerance.
        assert np.linalg.norm(TARGETS[k] + step - full[k]) < 5e-4 * max(length, 1.0) ** 2


def test_locate_stops_at_an_empty_or_edge_window():
    moments = moments_for(TARGETS)
    rays = LINEAR.rays_of(2)
    moments[rays[1]][0] = 0.0
    assert LINEAR.locate(2, moments) == rays[1]
    moments = moments_for(TARGETS)
    moments[rays[0]][3] = 5.0
    assert LINEAR.locate(2, moments) == rays[0]


def test_mixed_camera_models_each_use_their_own_lens():
    """A collinearity camera beside DLT cameras: each ray's derivative and prediction come from
    its own camera, so one step still lands on the full intersection."""
    collinearity = DISTORTED[0].decompose().camera
    assert not isinstance(collinearity, DLTCamera)
    mixed = [collinearity, DISTORTED[1], DISTORTED[2]]
    layout = plan_windows(mixed, NAMES, TARGETS, np.full(8, 8.0), 2.0, target_names=IDS)
    rays = layout.usable_rays()
    linear = LinearisedIntersections(mixed, TARGETS, rays, layout.monitored)
    moved = TARGETS + np.array([0.6, -0.4, 0.3])
    obs = np.full((3, len(TARGETS), 2), np.nan)
    moments = []
    for ray in rays:
        xy = mixed[ray.camera].project(moved[ray.target][None])[0]
        obs[ray.camera, ray.target] = xy
        r = xy - ray.predicted_mm
        moments.append([1.0, float(r[0]), float(r[1]), 0.0])
    full = intersect(mixed, obs).points
    for n, k in enumerate(linear.targets):
        assert linear.locate(n, moments) == -1
        step = np.array([linear.dx, linear.dy, linear.dz])
        assert np.linalg.norm(TARGETS[k] + step - full[k]) < 5e-4


def test_a_target_needs_two_rays():
    one = [r for r in RAYS if not (r.target == LINEAR.targets[0] and r.camera > 0)]
    with pytest.raises(InputError, match="2 are needed"):
        LinearisedIntersections(DISTORTED, TARGETS, one, LINEAR.targets)


def test_parallel_rays_are_degenerate():
    twin = [DISTORTED[0], DISTORTED[0]]
    layout = plan_windows(twin, ("a", "b"), TARGETS[:1], np.array([8.0]), 2.0)
    with pytest.raises(DegenerateGeometry, match="do not fix"):
        LinearisedIntersections(twin, TARGETS[:1], layout.usable_rays(), (0,))


rotations = st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
shifts = st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0))


@settings(max_examples=60, deadline=None)
@given(rotvec_deg=rotations, translation=shifts, noise_seed=st.integers(0, 2**16))
def test_point_transfer_is_the_closed_form_rigid_transform(rotvec_deg, translation, noise_seed):
    from spg.geometry.rotation import matrix_from_axis_angle

    R = matrix_from_axis_angle(np.radians(rotvec_deg))
    rng = np.random.default_rng(noise_seed)
    moved = TARGETS @ R.T + np.asarray(translation) + rng.normal(0.0, 0.05, TARGETS.shape)
    points = np.vstack([TUMOUR, ENTRY])
    transfer = PointTransfer(TARGETS, points)
    D = moved - TARGETS
    got = transfer.update(D)
    fit = similarity_closed_form(
        TARGETS, moved, source="beam", target="beam", scale=ScaleMode.FIXED, fixed_scale=1.0
    )
    want = np.linalg.norm(fit.apply(points) - points, axis=1)
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(transfer.rotation, fit.rotation, atol=1e-9)


def test_point_transfer_beyond_the_closed_form_takes_the_svd():
    from spg.geometry.rotation import matrix_from_axis_angle

    R = matrix_from_axis_angle(np.radians([0.0, 150.0, 20.0]))  # beyond the quaternion's 120°
    moved = TARGETS @ R.T + np.array([1.0, -2.0, 0.5])
    points = np.vstack([TUMOUR, ENTRY])
    transfer = PointTransfer(TARGETS, points)
    got = transfer.update(moved - TARGETS)
    np.testing.assert_allclose(transfer.rotation, R, atol=1e-12)
    want = np.linalg.norm(
        (points - TARGETS.mean(axis=0)) @ R.T + moved.mean(axis=0) - points, axis=1
    )
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert transfer.mean_mm == pytest.approx(tuple((moved - TARGETS).mean(axis=0)), abs=1e-12)


def test_point_transfer_needs_three_targets_off_a_line():
    with pytest.raises(DegenerateGeometry, match="at least 3"):
        PointTransfer(TARGETS[:2], TUMOUR[None])
    line = np.outer(np.arange(4.0), [1.0, 2.0, 0.5])
    with pytest.raises(DegenerateGeometry, match="collinear"):
        PointTransfer(line, TUMOUR[None])
