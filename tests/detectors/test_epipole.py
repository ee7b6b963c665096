"""The epipole from the plane parallax of all matches, the ghost filter and the plane's pose, on physical rigs.

Pinhole cameras look at the ground plane z = 0 with a box and a wall on it; the matches are
projections of 3D points (with noise), random mismatches, and in one case ghosts of a
periodic texture rendered on the plane.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import det_synth as syn
import numpy as np
import pytest

from detectors.epipole import (
    ParallaxOptions,
    direction_angle_deg,
    epipolar_distance_px,
    epipole_from_parallax,
    epipole_from_plane_pose,
    ghost_matches,
    plane_explained_ncc,
    square_normal,
)
from shadow.failure import Failed

SIZE = (640, 480)
CENTRE = np.array([(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2])


def _rig(kind: str) -> syn.Rig:
    """``far``: cameras 25 degrees apart (the epipole far outside B); ``infinity``: a rectified
    pair (at infinity along x); ``inside``: B behind A on its line of sight (inside B)."""
    if kind == "far":
        return syn.rig(SIZE)
    if kind == "infinity":
        return syn.rig(SIZE, rectified=True)
    c_a = np.array([0.2, -2.8, 2.2])
    a = syn.look_at(c_a, np.zeros(3), 0.9 * SIZE[0], SIZE)
    c_b = c_a - 3.0 * a[1][2] + 0.3 * a[1][0]  # backwards along A's axis, a little sideways
    return syn.Rig(a, syn.look_at(c_b, np.zeros(3), 0.9 * SIZE[0], SIZE), SIZE)


def _true_epipole(r: syn.Rig) -> np.ndarray:
    K, R, t = r.cam_b
    e = K @ (R @ r.centre("a") + t)
    return e / np.linalg.norm(e)


def _in_both(r: syn.Rig, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xa, xb = syn.project(*r.cam_a, X), syn.project(*r.cam_b, X)
    w, h = r.size
    ok = np.all((xa >= 5) & (xa <= [w - 6, h - 6]) & (xb >= 5) & (xb <= [w - 6, h - 6]), axis=1)
    for cam in (r.cam_a, r.cam_b):  # in front of both cameras
        K, R, t = cam
        ok &= (X @ R.T + t)[:, 2] > 0.1
    return xa[ok], xb[ok]


def _off_plane(rng, n: int) -> np.ndarray:
    """Points on a box (0.5 x 0.5 x 0.6 m, on the plane) and on a wall (y = 1.2, up to 1.5 m)."""
    k = n // 2
    face = rng.integers(0, 5, k)
    u, v = rng.uniform(-0.25, 0.25, k), rng.uniform(0.05, 0.6, k)
    box = np.select([face[:, None] == i for i in range(5)],
                    [np.c_[u, np.full(k, -0.25), v], np.c_[u, np.full(k, 0.25), v], np.c_[np.full(k, -0.25), u, v],
                     np.c_[np.full(k, 0.25), u, v], np.c_[u, rng.uniform(-0.25, 0.25, k), np.full(k, 0.6)]])
    wall = np.c_[rng.uniform(-1.5, 1.5, n - k), np.full(n - k, 1.2), rng.uniform(0.05, 1.5, n - k)]
    return np.vstack([box, wall])


def _plane_points(rng, r: syn.Rig, n: int, noise: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H_ab fitted to n noisy plane matches, their x_a, x_b)."""
    xa, xb = _in_both(r, np.c_[rng.uniform(-1.5, 1.5, (4 * n, 2)), np.zeros(4 * n)])
    xa, xb = xa[:n] + rng.normal(0, noise, (n, 2)), xb[:n] + rng.normal(0, noise, (n, 2))
    H, _ = cv2.findHomography(xa, xb, 0)
    return H, xa, xb


def _matches(r: syn.Rig, seed: int, n_off: int = 80, n_plane: int = 100, outliers: float = 0.5, noise: float = 0.5):
    """Off-plane matches with noise, plane matches, random mismatches (``outliers`` of the
    non-plane ones), the fitted homography and its points, and the off-plane mask."""
    rng = np.random.default_rng(seed)
    H, pa, pb = _plane_points(rng, r, 150, 0.3)
    xa, xb = _in_both(r, _off_plane(rng, 4 * n_off))
    xa, xb = xa[:n_off], xb[:n_off]
    n_out = int(round(outliers / (1 - outliers) * len(xa)))
    oa = rng.uniform([10, 10], [SIZE[0] - 10, SIZE[1] - 10], (n_out, 2))
    ob = rng.uniform([10, 10], [SIZE[0] - 10, SIZE[1] - 10], (n_out, 2))
    qa, qb = _in_both(r, np.c_[rng.uniform(-1.5, 1.5, (4 * n_plane, 2)), np.zeros(4 * n_plane)])
    qa, qb = qa[:n_plane], qb[:n_plane]
    x_a = np.vstack([xa, oa, qa]) + rng.normal(0, noise, (len(xa) + n_out + len(qa), 2))
    x_b = np.vstack([xb, ob, qb]) + rng.normal(0, noise, (len(xa) + n_out + len(qa), 2))
    true = np.r_[np.ones(len(xa), bool), np.zeros(n_out + len(qa), bool)]
    return x_a, x_b, H, (pa, pb), true


@pytest.mark.parametrize("kind", ["far", "infinity", "inside"])
@pytest.mark.parametrize("outliers", [0.2, 0.5, 0.9])
def test_the_epipole_of_off_plane_matches_among_mismatches(kind, outliers):
    """Box and wall points with 0.5 px of noise, 20-90 % random mismatches among them, and
    plane points (no parallax, not used), the plane's homography fitted to noisy points: the
    fit finds the cameras' epipole, its inliers are the true matches, and its uncertainty
    covers its error (measured over five seeds: at most 1.3 degrees, 1.3 of its uncertainties;
    inside the image at most 9 px)."""
    r = _rig(kind)
    x_a, x_b, H, plane, true = _matches(r, seed=3, outliers=outliers)
    fit = epipole_from_parallax(x_a, x_b, H, centre=CENTRE, plane_points=plane)
    assert not isinstance(fit, Failed), fit.reason
    e = _true_epipole(r)
    if kind == "inside":
        assert abs(e[2]) > 1e-3 and np.all(np.abs(e[:2] / e[2] - CENTRE) < [320, 240])  # the rig is as named
        assert np.linalg.norm(fit.e_b[:2] / fit.e_b[2] - e[:2] / e[2]) < 12.0  # pixels
    else:
        err = direction_angle_deg(fit.e_b, e, CENTRE)
        assert err < 1.5 and err < 3 * fit.uncertainty_deg, (err, fit.uncertainty_deg)
        assert fit.uncertainty_deg < 2.0
    if kind == "infinity":
        assert abs(fit.e_b[2]) < 1e-3  # homogeneous, at infinity
    usable = true & (np.linalg.norm(x_b - syn.apply_h(H, x_a), axis=1) >= 3.0)
    assert fit.inliers[usable].mean() > 0.9 and fit.inliers[~true].mean() < 0.05
    assert not fit.inliers[true & ~usable].any()  # too little parallax to be used
    assert fit.residual_px < 1.0 and fit.used < len(x_a) and fit.log_nfa < -3
    if outliers == 0.9:  # about 10 % inliers: far more than a default 200 hypotheses
        assert fit.iterations > 500


def test_the_fit_is_deterministic_and_its_residuals_are_point_to_line_distances():
    r = _rig("far")
    x_a, x_b, H, plane, _ = _matches(r, seed=5)
    one = epipole_from_parallax(x_a, x_b, H, centre=CENTRE, plane_points=plane)
    two = epipole_from_parallax(x_a, x_b, H, centre=CENTRE, plane_points=plane)
    assert np.array_equal(one.e_b, two.e_b) and one.uncertainty_deg == two.uncertainty_deg
    used = ~np.isnan(one.residuals_px)
    assert np.allclose(one.residuals_px[used], epipolar_distance_px(one.e_b, H, x_a, x_b)[used])
    assert np.isclose(np.linalg.norm(one.e_b), 1.0)


def test_the_uncertainty_grows_with_the_plane_homography_error():
    """The plane's points enter the uncertainty: a homography fitted to few, noisy points
    turns every parallax line alike, which a resampling of the matches alone cannot see."""
    r = _rig("far")
    rng = np.random.default_rng(8)
    x_a, x_b, _, _, _ = _matches(r, seed=8, outliers=0.3, noise=0.3)
    tight = _plane_points(rng, r, 150, 0.2)
    loose = _plane_points(rng, r, 12, 1.5)
    a = epipole_from_parallax(x_a, x_b, tight[0], centre=CENTRE, plane_points=tight[1:])
    b = epipole_from_parallax(x_a, x_b, loose[0], centre=CENTRE, plane_points=loose[1:])
    assert b.uncertainty_deg > 2 * a.uncertainty_deg
    assert b.plane_deg > a.plane_deg > 0 and np.isfinite(b.statistical_deg)
    err = direction_angle_deg(b.e_b, _true_epipole(r), CENTRE)
    assert err < 3 * b.uncertainty_deg


def test_a_flat_scene_has_no_parallax():
    r = _rig("far")
    rng = np.random.default_rng(1)
    H, pa, pb = _plane_points(rng, r, 300, 0.5)
    got = epipole_from_parallax(pa, pb, H, centre=CENTRE)
    assert isinstance(got, Failed) and got.reason.startswith("no parallax")
    assert "pure rotation or show a flat scene" in got.reason


def test_a_pure_rotation_has_no_parallax():
    """The cameras share a centre: every point, at any depth, moves by the infinite homography."""
    K, R_a, t_a = syn.look_at(np.array([0.0, -2.8, 2.2]), np.zeros(3), 576.0, SIZE)
    c = np.array([0.0, -2.8, 2.2])
    K2, R_b, _ = syn.look_at(c, np.array([0.4, 0.1, 0.0]), 576.0, SIZE)
    r = syn.Rig((K, R_a, t_a), (K2, R_b, -R_b @ c), SIZE)
    rng = np.random.default_rng(2)
    X = np.vstack([np.c_[rng.uniform(-1.5, 1.5, (300, 2)), np.zeros(300)], _off_plane(rng, 300)])
    xa, xb = _in_both(r, X)
    H = K2 @ R_b @ R_a.T @ np.linalg.inv(K)  # the plane's homography is the rotation's
    got = epipole_from_parallax(xa + rng.normal(0, 0.3, xa.shape), xb + rng.normal(0, 0.3, xb.shape), H)
    assert isinstance(got, Failed) and got.reason.startswith("no parallax") and "pure rotation" in got.reason


def test_too_few_matches_and_only_mismatches_fail_clearly():
    r = _rig("far")
    x_a, x_b, H, _, true = _matches(r, seed=4, n_off=5, outliers=0.0)
    few = epipole_from_parallax(x_a[true], x_b[true], H)
    assert isinstance(few, Failed) and "5 of 5 matches are off the plane" in few.reason
    rng = np.random.default_rng(4)
    ra, rb = rng.uniform(0, 600, (300, 2)), rng.uniform(0, 450, (300, 2))
    none = epipole_from_parallax(ra, rb, H)
    assert isinstance(none, Failed) and none.reason.startswith("no consistent parallax")
    with pytest.raises(ValueError):
        epipole_from_parallax(ra, rb[:10], H)


# --- ghosts of a periodic texture ------------------------------------------------------------

PERIOD_PX = 24  # texture pixels; 1 cm each on the plane
TEXTURE_M = 0.01


def _periodic_texture(seed: int, side: int = 480) -> np.ndarray:
    rng = np.random.default_rng(seed)
    tile = rng.normal(0, 1, (PERIOD_PX, PERIOD_PX))
    big = cv2.GaussianBlur(np.tile(tile, (3, 3)), (0, 0), 1.5)[PERIOD_PX:2 * PERIOD_PX, PERIOD_PX:2 * PERIOD_PX]
    big = np.tile(big, (side // PERIOD_PX, side // PERIOD_PX))
    return np.clip(128 + 40 * big / big.std(), 0, 255).astype(np.float32)


def _render_plane(tex: np.ndarray, cam) -> np.ndarray:
    """The plane z = 0 textured with ``tex`` (centred on the origin, TEXTURE_M per pixel) seen by ``cam``."""
    K, R, t = cam
    G = K @ np.column_stack([R[:, 0], R[:, 1], t])  # plane (X, Y) -> pixel
    half = tex.shape[0] / 2
    S = np.array([[TEXTURE_M, 0, -half * TEXTURE_M], [0, TEXTURE_M, -half * TEXTURE_M], [0, 0, 1.0]])
    return cv2.warpPerspective(tex, G @ S, SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)


def _ghost_scene(seed: int = 0):
    """Images of a periodic ground with textured stickers at off-plane points, and the matches:
    the off-plane points' (true), and plane points matched one texture period away along y
    (ghosts), which pull the epipole to that direction's vanishing point."""
    r = _rig("far")
    rng = np.random.default_rng(seed)
    tex = _periodic_texture(seed)
    img = [_render_plane(tex, cam) for cam in (r.cam_a, r.cam_b)]
    xa, xb = _in_both(r, _off_plane(rng, 200))
    xa, xb = xa[:40], xb[:40]
    for pa, pb in zip(xa, xb):  # each off-plane point shows its own texture in both views
        patch = rng.uniform(0, 255, (5, 5)).astype(np.float32)
        patch = cv2.resize(patch, (19, 19), interpolation=cv2.INTER_CUBIC)
        for im, p in ((img[0], pa), (img[1], pb)):
            x, y = np.round(p).astype(int)
            y0, x0 = max(y - 9, 0), max(x - 9, 0)
            sub = im[y0:y + 10, x0:x + 10]
            sub[:] = patch[y0 - (y - 9):y0 - (y - 9) + sub.shape[0], x0 - (x - 9):x0 - (x - 9) + sub.shape[1]]
    P = np.c_[rng.uniform(-1.0, 1.0, (600, 2)), np.zeros(600)]
    ga, _ = _in_both(r, P)
    ghost_a = syn.project(*r.cam_a, P)
    ghost_b = syn.project(*r.cam_b, P + [0.0, PERIOD_PX * TEXTURE_M, 0.0])  # the same texture, one period on
    w, h = SIZE
    ok = np.all((ghost_a >= 12) & (ghost_a <= [w - 13, h - 13]) & (ghost_b >= 12) & (ghost_b <= [w - 13, h - 13]), axis=1)
    far_a = np.min(np.linalg.norm(ghost_a[:, None] - xa[None], axis=2), axis=1) > 25
    far_b = np.min(np.linalg.norm(ghost_b[:, None] - xb[None], axis=2), axis=1) > 25
    keep = np.flatnonzero(ok & far_a & far_b)[:150]
    x_a = np.vstack([xa, ghost_a[keep]]) + rng.normal(0, 0.3, (len(xa) + len(keep), 2))
    x_b = np.vstack([xb, ghost_b[keep]]) + rng.normal(0, 0.3, (len(xa) + len(keep), 2))
    H = syn.ground_homography(r)
    true = np.r_[np.ones(len(xa), bool), np.zeros(len(keep), bool)]
    to8 = [np.clip(i, 0, 255).astype(np.uint8) for i in img]
    return r, to8, x_a, x_b, H, true


def test_ghosts_of_a_periodic_texture_are_rejected_and_the_epipole_holds():
    """Matches one texture period apart on the plane behave exactly like parallax and
    outnumber the true ones (150 to 40): fitted as they are, the epipole goes to the period's
    vanishing point. Their patches agree with the other view warped through the plane, the
    off-plane points' do not: the filter leaves them out and the fit stays within 1 degree."""
    r, (a, b), x_a, x_b, H, true = _ghost_scene()
    assert (~true).sum() >= 100
    e = _true_epipole(r)
    raw = epipole_from_parallax(x_a, x_b, H, centre=CENTRE)
    assert isinstance(raw, Failed) or direction_angle_deg(raw.e_b, e, CENTRE) > 5.0
    ghosts = ghost_matches(a, b, H, x_a, x_b)
    assert ghosts[~true].mean() > 0.95 and ghosts[true].mean() < 0.1
    ncc_a, ncc_b = plane_explained_ncc(a, b, H, x_a, x_b)
    assert np.nanmedian(ncc_a[~true]) > 0.9 and np.nanmedian(ncc_a[true]) < 0.3 and np.nanmedian(ncc_b[~true]) > 0.9
    fit = epipole_from_parallax(x_a[~ghosts], x_b[~ghosts], H, centre=CENTRE)
    assert not isinstance(fit, Failed), fit.reason
    assert direction_angle_deg(fit.e_b, e, CENTRE) < 1.0


def test_the_ghost_filter_leaves_out_plane_points_and_the_unverifiable():
    """Matches with no parallax are plane points (left out unlooked); a match whose patches
    neither view can check through the plane (both outside the other view) is left out too."""
    r, (a, b), x_a, x_b, H, true = _ghost_scene(seed=1)
    on_plane = syn.apply_h(H, x_a[:5])
    got = ghost_matches(a, b, H, np.vstack([x_a[:5], [[3.0, 3.0]]]), np.vstack([on_plane, [[SIZE[0] - 4.0, 3.0]]]),
                        replace(ParallaxOptions(), ghost_radius=7))
    assert got.all()


# --- the plane's pose --------------------------------------------------------------------------


def _square(cam, centre_xy, side: float = 0.2) -> np.ndarray:
    c = np.asarray(centre_xy, float)
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side]]) + c
    return syn.project(*cam, np.c_[corners, np.zeros(4)])


@pytest.mark.parametrize("kind", ["far", "infinity", "inside"])
def test_the_plane_pose_gives_the_epipole(kind):
    """The calibrated plane homography decomposed: the physically valid solution, chosen by the
    normal of a marker square seen in A, gives ``e_b = K_b t`` within a small angle of the
    cameras' (homography from noisy plane points)."""
    r = _rig(kind)
    rng = np.random.default_rng(6)
    H, pa, pb = _plane_points(rng, r, 150, 0.3)
    K_a, K_b = r.cam_a[0], r.cam_b[0]
    normal = square_normal(_square(r.cam_a, [-0.1, -0.1]), K_a)
    R_a = r.cam_a[1]
    assert np.degrees(np.arccos(min(1.0, abs(normal @ (R_a @ [0, 0, 1.0]))))) < 0.5  # the ground's normal, in A's frame
    sols = epipole_from_plane_pose(H, K_a, K_b, pa, pb, normal_a=normal)
    assert not isinstance(sols, Failed) and len(sols) == 1
    e = _true_epipole(r)
    if kind == "inside":
        assert np.linalg.norm(sols[0].e_b[:2] / sols[0].e_b[2] - e[:2] / e[2]) < 10.0
    else:
        assert direction_angle_deg(sols[0].e_b, e, CENTRE) < 1.0
    # the rotation too: R_b R_a^T
    assert np.degrees(np.arccos(np.clip((np.trace(sols[0].R.T @ r.cam_b[1] @ R_a.T) - 1) / 2, -1, 1))) < 1.0
    # without the normal, every solution left puts the plane in front of both cameras, and one is the truth
    all_ = epipole_from_plane_pose(H, K_a, K_b, pa, pb)
    assert 1 <= len(all_) <= 2 and min(direction_angle_deg(s.e_b, e, CENTRE) for s in all_) < 1.0


def test_the_plane_pose_of_a_pure_rotation_fails():
    K, R_a, t_a = syn.look_at(np.array([0.0, -2.8, 2.2]), np.zeros(3), 576.0, SIZE)
    _, R_b, _ = syn.look_at(np.array([0.0, -2.8, 2.2]), np.array([0.3, 0.0, 0.0]), 576.0, SIZE)
    H = K @ R_b @ R_a.T @ np.linalg.inv(K)
    got = epipole_from_plane_pose(H, K, K)
    assert isinstance(got, Failed)


def test_the_pose_and_the_parallax_fit_agree():
    """The two independent estimates of one rig, compared as the run compares them."""
    r = _rig("far")
    x_a, x_b, H, plane, _ = _matches(r, seed=9, outliers=0.5)
    fit = epipole_from_parallax(x_a, x_b, H, centre=CENTRE, plane_points=plane)
    normal = square_normal(_square(r.cam_a, [0.0, 0.0]), r.cam_a[0])
    pose = epipole_from_plane_pose(H, r.cam_a[0], r.cam_b[0], *plane, normal_a=normal)
    assert direction_angle_deg(fit.e_b, pose[0].e_b, CENTRE) < 3 * fit.uncertainty_deg + 0.5


# --- in the automatic run ----------------------------------------------------------------------


def _truth_epipole(scene) -> np.ndarray:
    return np.append(scene.cameras["b"].project(scene.cameras["a"].centre[None])[0], 1.0)


def test_on_gravel_every_off_plane_match_is_a_ghost_and_the_fit_says_so():
    """box_markers: its objects are untextured and its floor is gravel, so of its 694 matches
    only ghosts of the gravel are off the plane. Unfiltered they agree on an epipole (here by
    chance near the true one: the baseline runs along the texture's tiles); filtered, two
    matches are left and the fit fails clearly."""
    from pipeline.config import resolve
    from pipeline.detection import Detection
    from pipeline.imageio import read_image
    from pipeline.objects import parallax_epipole
    from pipeline.planes import find_planes
    from pipeline.scenes import load_scene

    sc = load_scene("box_markers")
    a, b = read_image(sc.image_a_path), read_image(sc.image_b_path)
    det = Detection()
    planes, _ = find_planes(a, b, resolve(), det)
    assert det.matches is not None and len(det.matches) == det.counts["matches"]
    raw = epipole_from_parallax(det.matches.xy_a, det.matches.xy_b, planes[0].H_ab)
    assert not isinstance(raw, Failed) and raw.inliers.sum() > 50  # the ghosts agree on one
    got = parallax_epipole(a, b, planes[0], det)
    assert isinstance(got, Failed) and "ghosts of its texture" in got.reason and "no parallax" in got.reason


@pytest.mark.parametrize("prefer", [False, True])
def test_the_run_checks_the_face_corners_with_the_parallax_of_all_matches(monkeypatch, prefer):
    """slab: the slab's top (a second plane of 697 matches) is parallax over the floor, so the
    fit over all matches finds the epipole 0.26 degrees off (uncertainty 0.55); the face
    corners' is 4.9 degrees off, and 4.6 from it: a warning says so, and with
    ``detect.parallax.prefer_when_disagreeing`` the parallax fit's is used (bench/auto_run.py:
    IoU 0.922 / 0.942 without, 0.930 / 0.945 with). The report keeps both."""
    import pipeline.auto as auto
    from pipeline.config import resolve
    from pipeline.imageio import read_image
    from pipeline.run import Timer
    from pipeline.scenes import load_scene

    found_e = []
    find = auto.find_epipole
    monkeypatch.setattr(auto, "find_epipole", lambda *args: found_e.append(find(*args)) or found_e[-1])
    sc = load_scene("slab")
    config = resolve(assignments=[f"detect.parallax.prefer_when_disagreeing={str(prefer).lower()}"])
    found = auto.detect_pair(read_image(sc.image_a_path), read_image(sc.image_b_path), config, Timer())
    epi, par = found.det.epipole, found.det.epipole["parallax"]
    assert par["inliers"] > 300 and par["uncertainty_deg"] < 1.5 and par["residual_px"] < 1.0
    assert "angle_deg" in epi["plane_pose"] and epi["plane_pose"]["f_px"][0] > 0  # the markers' check, reported
    centre = np.array([sc.width / 2, sc.height / 2])
    err = direction_angle_deg(found_e[0], _truth_epipole(sc), centre)
    if prefer:
        assert epi["source"] == "plane parallax of all matches" and epi["overruled"]["source"] == "object face corners"
        assert any("the latter used" in w for w in found.det.warnings)
        assert par["angle_deg"] == 0.0 and err < 3 * par["uncertainty_deg"]
    else:
        assert epi["source"] == "object face corners"
        assert any("the former used" in w for w in found.det.warnings)
        assert par["angle_deg"] > 3 * par["uncertainty_deg"] and err > 3.0


def test_the_run_can_leave_the_parallax_fit_out():
    """``detect.parallax.enabled=false``: the epipole of the objects alone, with neither check."""
    import pipeline.auto as auto
    from pipeline.config import resolve
    from pipeline.imageio import read_image
    from pipeline.run import Timer
    from pipeline.scenes import load_scene

    sc = load_scene("box_markers")
    config = resolve(assignments=["detect.parallax.enabled=false"])
    found = auto.detect_pair(read_image(sc.image_a_path), read_image(sc.image_b_path), config, Timer())
    assert found.det.epipole["source"] == "object face corners"
    assert "parallax" not in found.det.epipole and "plane_pose" not in found.det.epipole


def test_region_matches_find_a_small_textured_object():
    """Matched region to region, a small textured box gives far more correct off-plane
    matches than the handful image-wide SIFT leaves it (25-30 of about 60 at 640x480)."""
    from detectors.epipole import region_matches
    from pipeline.synthetic import make_scene, ray_cast, render_textured

    scene = make_scene("box", 4, size=(640, 480))
    a, b = render_textured(scene, 0, seed=5, noise=1.5), render_textured(scene, 1, seed=5, noise=1.5)
    (la, pts), (lb, _) = ray_cast(scene, 0), ray_cast(scene, 1)
    x_a, x_b = region_matches(a, b, la == -2, lb == -2)
    xi = np.clip(np.rint(x_a).astype(int), 0, [639, 479])
    truth = scene.cameras[1].project(pts[xi[:, 1], xi[:, 0]])
    correct = (la[xi[:, 1], xi[:, 0]] == -2) & (np.linalg.norm(truth - x_b, axis=1) < 2.0)
    assert correct.sum() >= 15
    empty = region_matches(a, b, np.zeros(la.shape, bool), lb == -2)
    assert empty[0].shape == (0, 2) and empty[1].shape == (0, 2)
