"""The vectorized clothing textures agree with the per-person reference implementation."""

from __future__ import annotations

import numpy as np

from reidmot.sim import body as B
from reidmot.sim import materials as M
from reidmot.sim.appearance import look_alike, sample_appearance


def test_vectorized_albedo_matches_reference():
    rng = np.random.default_rng(0)
    apps = [sample_appearance(rng) for _ in range(30)]
    apps += [look_alike(rng, a) for a in apps[:10]]
    tab = M.AppearanceTable(apps)
    for i, a in enumerate(apps):
        for part in (B.HEAD, B.TORSO, B.HIPS, B.BAG):
            q = rng.uniform(-1, 1, (100, 3))
            h = rng.uniform(0, 2, 100)
            ref = M.ellipsoid_albedo(a, part, q, h)
            vec = M.ellipsoid_albedo_vec(tab, np.full(100, i), np.full(100, part), q, h)
            np.testing.assert_allclose(vec, ref)
        for part in (B.NECK, B.UPPER_ARM, B.FOREARM, B.THIGH, B.SHIN, B.FOOT):
            s = rng.uniform(0, 1, 100)
            np.testing.assert_allclose(M.capsule_albedo_vec(tab, np.full(100, i), np.full(100, part), s),
                                       M.capsule_albedo(a, part, s))


def test_look_alikes_differ_in_a_detail_but_share_the_style():
    rng = np.random.default_rng(4)
    for _ in range(20):
        a = sample_appearance(rng)
        b = look_alike(rng, a)
        assert a != b
        assert abs(a.height - b.height) <= 0.04 + 1e-9 and abs(a.build - b.build) <= 0.03 + 1e-9
        assert np.abs(np.subtract(a.shirt, b.shirt)).max() < 0.5
