"""The vectorised per-frame path (all targets at once) against the scalar one, and the ray
residuals it gives for the ray-consistency check (§8.5)."""

from __future__ import annotations

import numpy as np

from tests.geometry.test_monitoring import LINEAR, RAYS, TARGETS, moments_for


def uv_of(moments):
    uv = np.zeros((len(moments) + 1, 2))
    for i, (m0, m1, m2, m3) in enumerate(moments):
        uv[i] = (m1 / m0, m2 / m0) if m0 > 0 and m3 == 0 else (np.nan, np.nan)
    return uv


def test_solve_is_locate_for_every_target():
    rng = np.random.default_rng(5)
    for _ in range(20):
        moved = TARGETS + rng.normal(0.0, 1.0, TARGETS.shape)
        moments = moments_for(moved)
        LINEAR.solve(uv_of(moments))
        for n in range(len(LINEAR)):
            assert LINEAR.locate(n, moments) == -1
            np.testing.assert_allclose(
                LINEAR.displacement[n], [LINEAR.dx, LINEAR.dy, LINEAR.dz], rtol=0, atol=1e-12
            )
            assert LINEAR.distance_sq[n] == np.sum(LINEAR.displacement[n] ** 2)


def test_a_bad_ray_makes_only_its_target_nan():
    moments = moments_for(TARGETS)
    rays = LINEAR.rays_of(2)
    moments[rays[1]][0] = 0.0
    LINEAR.solve(uv_of(moments))
    assert np.isnan(LINEAR.distance_sq[2])
    assert np.isfinite(np.delete(LINEAR.distance_sq, 2)).all()


def test_residuals_vanish_for_a_rigid_move_and_show_a_one_camera_shift():
    moved = TARGETS + np.array([0.8, -0.5, 0.3])
    moments = moments_for(moved)
    LINEAR.solve(uv_of(moments))
    # Consistent rays: only the linearisation's second-order error is left (< 1e-5 image mm).
    assert np.abs(LINEAR.residual).max() < 1e-5
    three = next(n for n in range(len(LINEAR)) if len(LINEAR.rays_of(n)) == 3)
    ray = LINEAR.rays_of(three)[0]
    moments[ray][1] += 0.01 * moments[ray][0]  # 0.01 image mm (about a pixel) in one camera
    LINEAR.solve(uv_of(moments))
    slots = LINEAR.residual[three].reshape(-1, 2)
    assert np.abs(slots[0, 0]) > 0.003 and np.abs(slots[0, 0]) == np.abs(slots[:, 0]).max()
    others = np.delete(np.arange(len(LINEAR)), three)
    assert np.abs(LINEAR.residual[others]).max() < 1e-5
    assert len(RAYS) == int((LINEAR.ray_slots < len(RAYS)).sum())
