import numpy as np
import pytest

from shadow.epipolar import fit_epipole, fundamental_from_plane, relative_affine_structure
from shadow.homography import fit_homography
from tests.conftest import scene, view_inputs


def parallel(u, v, tol=1e-8):
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    return np.linalg.norm(np.cross(u, v)) < tol


def true_epipole_b(sc):
    """Image of C_A in view B, homogeneous (independent of any fitting)."""
    cb = sc.cameras[1]
    return cb.K @ (cb.R @ sc.cameras[0].centre + cb.t)


@pytest.mark.parametrize("kind", ["box", "rectified", "unequal", "two_boxes"])
def test_epipole_is_the_image_of_the_other_camera(kind):
    geom, corr, _ = view_inputs(kind, 0)
    e = true_epipole_b(scene(kind))
    assert parallel(geom.frame.e_other, e)
    if kind == "rectified":
        assert abs(e[2]) < 1e-9 * np.linalg.norm(e)  # at infinity, and handled
    # e_own is the image of C_B in A.
    ca = scene(kind).cameras[0]
    assert parallel(geom.frame.e_own, ca.K @ (ca.R @ scene(kind).cameras[1].centre + ca.t))


@pytest.mark.parametrize("kind", ["box", "rectified"])
def test_fundamental_matrix_satisfies_the_epipolar_constraint(kind):
    sc = scene(kind)
    rng = np.random.default_rng(3)
    world = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0], (30, 3))
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    geom, _, _ = view_inputs(kind, 0)
    F = fundamental_from_plane(geom.homographies[0], geom.frame.e_other)
    lines = np.c_[xa, np.ones(30)] @ F.T
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    assert np.max(np.abs((lines * np.c_[xb, np.ones(30)]).sum(1))) < 1e-6


def test_relative_affine_structure_is_zero_on_the_plane_and_signed_by_side():
    sc = scene("box")
    geom, _, _ = view_inputs("box", 0)
    rng = np.random.default_rng(5)
    on = np.c_[rng.uniform(-1, 1, (10, 2)), np.zeros(10)]
    above = on + [0, 0, 0.3]
    below = on - [0, 0, 0.3]
    g = {}
    for name, pts in (("on", on), ("above", above), ("below", below)):
        xa, xb = sc.cameras[0].project(pts), sc.cameras[1].project(pts)
        g[name] = relative_affine_structure(geom.frame.H, geom.frame.e_other, xa, xb)
    assert np.max(np.abs(g["on"])) < 1e-9 * np.max(np.abs(g["above"]))
    assert np.all(g["above"] > 0) and np.all(g["below"] < 0)


def test_epipole_needs_parallax():
    sc = scene("box")
    world = np.c_[np.random.default_rng(0).uniform(-1, 1, (8, 2)), np.zeros(8)]
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    H = fit_homography(xa, xb)
    result = fit_epipole(H, xa, xb)
    assert not result and "parallax" in result.reason


def test_two_parallax_lines_give_their_meeting_point():
    sc = scene("box")
    geom, _, _ = view_inputs("box", 0)
    X = np.array([[0.1, 0.2, 0.5], [-0.2, 0.1, 0.4]])
    xa, xb = sc.cameras[0].project(X), sc.cameras[1].project(X)
    result = fit_epipole(geom.frame.H, xa, xb)
    assert result and parallel(result.e, true_epipole_b(sc), tol=1e-6)


def test_parallax_weighting_resists_a_short_noisy_line():
    """A point with 1 px of parallax and 1 px of error must not pull the epipole far."""
    sc = scene("box")
    geom, _, _ = view_inputs("box", 0)
    rng = np.random.default_rng(2)
    X = rng.uniform([-0.3, -0.3, 0.3], [0.3, 0.3, 0.8], (8, 3))
    xa, xb = sc.cameras[0].project(X), sc.cameras[1].project(X)
    near = np.array([[0.05, 0.05, 0.004]])  # 4 mm above the plane: about a pixel of parallax
    xa = np.vstack([xa, sc.cameras[0].project(near)])
    xb = np.vstack([xb, sc.cameras[1].project(near) + [0.0, 1.0]])
    true_e = true_epipole_b(sc)

    def angle(e):
        return np.degrees(np.arccos(abs(e @ true_e) / (np.linalg.norm(e) * np.linalg.norm(true_e))))

    weighted = angle(fit_epipole(geom.frame.H, xa, xb).e)
    equal = angle(fit_epipole(geom.frame.H, xa, xb, weights=np.ones(len(xa))).e)
    assert weighted < 5.0 and weighted < equal / 5  # measured: 2.8 against 24.6 degrees
