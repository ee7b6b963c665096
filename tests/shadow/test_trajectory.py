import numpy as np
import pytest

from shadow.epipolar import relative_affine_structure
from shadow.trajectory import (
    closed_form_shadow,
    mu_from_tau,
    propagate_edges,
    shadow_polygon,
    tau_from_mu,
)
from tests.conftest import scene, view_inputs


def ray_traced_shadow(sc, X, mu, k=0, view=0):
    """Shadow of 3D point X under L(mu) on plane k, projected into a view (3D truth)."""
    ca, cb = sc.cameras[0].centre, sc.cameras[1].centre
    L = ca + mu * (cb - ca)
    p = sc.planes[k]
    t = (p.d - p.normal @ L) / (p.normal @ (X - L))
    return sc.cameras[view].project((L + t * (X - L))[None])[0]


@pytest.mark.parametrize("rho", [0.3, 1.0, 2.5])
def test_tau_and_mu_are_inverse(rho):
    mu = np.linspace(-0.5, 1.5, 11)
    assert np.allclose(mu_from_tau(tau_from_mu(mu, rho), rho), mu)


@pytest.mark.parametrize("kind", ["box", "rectified", "unequal"])
@pytest.mark.parametrize("view", [0, 1])
def test_closed_form_trajectory_matches_ray_traced_shadows(kind, view):
    sc = scene(kind)
    geom, corr, _ = view_inputs(kind, view)
    rng = np.random.default_rng(7)
    X = rng.uniform([-0.3, -0.3, 0.05], [0.3, 0.3, 0.8], (20, 3))
    cams = sc.cameras if view == 0 else sc.cameras[::-1]
    x_own, x_other = cams[0].project(X), cams[1].project(X)
    gamma = relative_affine_structure(geom.frame.H, geom.frame.e_other, x_own, x_other)
    for mu_ab in rng.uniform(0, 1, 5):
        mu = mu_ab if view == 0 else 1 - mu_ab
        s = closed_form_shadow(x_own, -gamma, geom.frame.e_own, tau_from_mu(mu, geom.frame.rho))
        truth = np.array([ray_traced_shadow(sc, x, mu_ab, view=view) for x in X])
        assert np.allclose(s[:, :2] / s[:, 2:3], truth, atol=1e-6)


@pytest.mark.parametrize("kind,k", [("wall", 1), ("slab", 1), ("wall", 0)])
def test_shadow_polygon_on_other_planes_matches_ray_tracing(kind, k):
    sc = scene(kind)
    geom, corr, lifted = view_inputs(kind, 0)
    obj = lifted[-1]
    world = sc.objects[-1].vertices
    top = [i for i in range(len(world)) if not sc.objects[-1].base[i]]
    plane = sc.planes[k]
    for mu in (0.2, 0.7):
        ca, cb = (c.centre for c in sc.cameras)
        L = ca + mu * (cb - ca)
        heights = world[top] @ plane.normal - plane.d
        h_light = L @ plane.normal - plane.d
        if not np.all((heights > 0) & (heights < h_light)):
            continue  # the segment's projection through the plane is clipped; compared elsewhere
        poly = shadow_polygon(geom.frame, k, obj.points[top][:3], mu)
        truth = np.array([ray_traced_shadow(sc, world[i], mu, k) for i in top[:3]])
        assert len(poly) == 3
        assert np.allclose(poly, truth, atol=1e-6)


def test_edge_propagation_reproduces_the_closed_form():
    geom, corr, lifted = view_inputs("box", 0)
    obj, src = lifted[0], corr.objects[0]
    x = src.x_a
    gamma = obj.points[:, 3]
    far = closed_form_shadow(x, -gamma, geom.frame.e_own, 1.0)
    far = far[:, :2] / far[:, 2:3]
    edges = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)])
    tau = 0.37
    truth = closed_form_shadow(x, -gamma, geom.frame.e_own, tau)
    truth = truth[:, :2] / truth[:, 2:3]
    out = propagate_edges(x, far, src.base, edges, 4, truth[4])
    assert np.allclose(out, truth, atol=1e-6)
