"""Levenberg-Marquardt damping of singular point blocks, and the BLAS pinned for the adjustment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from threadpoolctl import threadpool_info

import spg.geometry.bundle.adjust as adjust_module
from spg.errors import InputError
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.problem import BundleOptions, ObservationSet, PointSet
from spg.geometry.bundle.synthesis import synthetic_network


def _point_between_its_two_images(seed: int):
    """P11 seen by img1 and img2 only, provisionally on the line through their centres."""
    net = synthetic_network(np.random.default_rng(seed), n_points=20, n_images=4)
    p = net.problem
    obs = p.observations
    keep = (obs.point != 10) | (obs.image <= 1)
    observations = ObservationSet(obs.image[keep], obs.point[keep], obs.xy[keep])
    c0, c1 = (np.array([im.exterior.Xc, im.exterior.Yc, im.exterior.Zc]) for im in p.images[:2])
    xyz = p.points.xyz.copy()
    xyz[10] = 0.5 * (c0 + c1)  # both rays from the centres lie on one line: V is singular
    points = PointSet(p.points.names, xyz, p.points.fixed)
    return net, dataclasses.replace(p, observations=observations, points=points)


def test_a_singular_point_block_of_two_rays_is_damped_not_refused():
    net, problem = _point_between_its_two_images(31)
    result = adjust_bundle(problem)
    assert result.converged, result.reason
    found = result.points.xyz
    assert np.abs(found - net.points).max() < 1e-6


def test_the_blas_is_pinned_during_the_adjustment_and_restored(monkeypatch):
    before = {i["filepath"]: i["num_threads"] for i in threadpool_info()}
    seen: list[dict[str, int]] = []
    inner = adjust_module._adjust

    def spy(problem, options):
        seen.append({i["filepath"]: i["num_threads"] for i in threadpool_info()})
        return inner(problem, options)

    monkeypatch.setattr(adjust_module, "_adjust", spy)
    net = synthetic_network(np.random.default_rng(32), n_points=20, n_images=4)
    adjust_bundle(net.problem, BundleOptions(covariance=False))
    blas = [i["filepath"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert blas, "numpy's BLAS is visible to threadpoolctl"
    assert all(seen[0][f] == 1 for f in blas)
    assert {i["filepath"]: i["num_threads"] for i in threadpool_info()} == before


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_blas_threads_must_be_a_positive_integer(bad):
    with pytest.raises(InputError, match="blas_threads"):
        BundleOptions(blas_threads=bad)
