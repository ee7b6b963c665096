"""Robust plane homographies, sequential planes, the epipole and guided matching, on physical rigs."""

from __future__ import annotations

import det_synth as syn
import numpy as np
import pytest

from detectors.robust import (
    EpipoleOptions,
    GuidedOptions,
    HomographyOptions,
    MultiPlaneOptions,
    fit_epipole_robust,
    fit_plane_homography,
    fit_planes,
    guided_corner_matches,
    homology_axis,
    homology_invariant,
    meet_between,
)
from detectors.types import Matches
from shadow.failure import Failed
from shadow.homography import transfer_error

SIZE = (640, 480)


def _visible(r: syn.Rig, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projections of (N, 3) points kept where both views see them: (x_a, x_b, kept mask)."""
    xa, xb = syn.project(*r.cam_a, X), syn.project(*r.cam_b, X)
    w, h = r.size
    ok = np.all((xa >= 0) & (xa <= [w - 1, h - 1]) & (xb >= 0) & (xb <= [w - 1, h - 1]), axis=1)
    return xa[ok], xb[ok], ok


def _ground(rng, n: int) -> np.ndarray:
    return np.c_[rng.uniform(-1.5, 1.5, (n, 2)), np.zeros(n)]


def _matches(xa: np.ndarray, xb: np.ndarray) -> Matches:
    n = len(xa)
    return Matches(xa, xb, np.ones(n), np.arange(n), np.arange(n))


def _with_outliers(rng, xa, xb, fraction: float):
    """Replace ``fraction`` of x_b by random pixels at known indices; returns (xa, xb, outlier mask)."""
    out = np.zeros(len(xa), bool)
    out[rng.choice(len(xa), int(round(fraction * len(xa))), replace=False)] = True
    xb = xb.copy()
    xb[out] = rng.uniform([0, 0], SIZE, (out.sum(), 2))
    return xa, xb, out


def _grid_error(H_est: np.ndarray, H_true: np.ndarray, xa: np.ndarray) -> float:
    """Largest transfer disagreement (px) over a grid spanning the points' bounding box in A."""
    lo, hi = xa.min(axis=0), xa.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 15), np.linspace(lo[1], hi[1], 15))
    grid = np.c_[gx.ravel(), gy.ravel()]
    return float(np.max(transfer_error(H_est, grid, syn.apply_h(H_true, grid))))


@pytest.mark.parametrize("method", ["magsac", "ransac"])
def test_homography_with_30_percent_outliers(method, rng):
    r = syn.rig(SIZE)
    xa, xb, _ = _visible(r, _ground(rng, 600))
    xa = xa + 0.3 * rng.standard_normal(xa.shape)
    xb = xb + 0.3 * rng.standard_normal(xb.shape)
    xa, xb, out = _with_outliers(rng, xa, xb, 0.3)
    fit = fit_plane_homography(_matches(xa, xb), HomographyOptions(method=method, threshold_px=1.5))
    assert fit, fit
    assert _grid_error(fit.H_ab, syn.ground_homography(r), xa[~out]) < 0.5
    # every planted outlier is rejected, almost every inlier is kept
    assert not np.any(fit.inliers & out)
    assert np.mean(fit.inliers[~out]) > 0.97
    assert fit.residuals_px.shape == (len(xa),)


def test_too_few_inliers_fails_with_counts(rng):
    xa = rng.uniform(0, 600, (420, 2))
    xb = rng.uniform(0, 600, (420, 2))
    fit = fit_plane_homography(_matches(xa, xb), HomographyOptions(min_inliers=30))
    assert isinstance(fit, Failed) and not fit
    assert "of 420 matches, needs 30" in fit.reason or "found no homography" in fit.reason


def test_too_few_matches_fails(rng):
    xa = rng.uniform(0, 600, (12, 2))
    fit = fit_plane_homography(_matches(xa, xa + 3.0))
    assert not fit and fit.reason == "12 matches, a plane needs 30"


def _object_points(rng, n: int) -> np.ndarray:
    """Points scattered in a 3D box above the ground (no plane through them)."""
    return np.c_[rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(0.2, 1.2, n)]


def test_single_plane_scene_gets_exactly_one_plane(rng):
    r = syn.rig(SIZE)
    X = np.concatenate([_ground(rng, 500), _object_points(rng, 80)])
    xa, xb, kept = _visible(r, X)
    xb = xb + 0.3 * rng.standard_normal(xb.shape)
    xa, xb, _ = _with_outliers(rng, xa, xb, 0.2)
    planes = fit_planes(_matches(xa, xb), MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5)))
    assert len(planes) == 1
    assert _grid_error(planes[0].H_ab, syn.ground_homography(r), xa[planes[0].inliers]) < 0.5


def test_two_plane_scene_gets_both_planes(rng):
    r = syn.rig(SIZE)
    wall = np.c_[rng.uniform(-1.5, 1.5, 300), np.full(300, 1.2), rng.uniform(0.0, 1.5, 300)]   # y = 1.2
    X = np.concatenate([_ground(rng, 500), wall])
    label = np.r_[np.zeros(500, int), np.ones(300, int)]
    xa, xb, kept = _visible(r, X)
    label = label[kept]
    xb = xb + 0.3 * rng.standard_normal(xb.shape)
    xa, xb, out = _with_outliers(rng, xa, xb, 0.15)
    planes = fit_planes(_matches(xa, xb), MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5)))
    assert len(planes) == 2
    for plane in planes:
        members = label[plane.inliers & ~out]
        major = np.bincount(members).argmax()
        assert np.mean(members == major) > 0.97
        assert np.mean(plane.inliers[(label == major) & ~out]) > 0.9
    assert {np.bincount(label[p.inliers & ~out]).argmax() for p in planes} == {0, 1}


def _true_epipole_a(r: syn.Rig) -> np.ndarray:
    K, R, t = r.cam_a
    e = K @ (R @ r.centre("b") + t)
    return e / np.linalg.norm(e)


def _equal_heights_rig() -> syn.Rig:
    f = 0.9 * SIZE[0]
    return syn.Rig(syn.look_at(np.array([-0.6, -2.8, 2.0]), np.zeros(3), f, SIZE),
                   syn.look_at(np.array([0.6, -2.6, 2.0]), np.zeros(3), f, SIZE), SIZE)


def _slab_scene(rng, r: syn.Rig, height: float):
    """Matches on the ground and on a parallel slab top z = height: (matches, labels 0/1)."""
    top = np.c_[rng.uniform(-0.6, 0.6, (300, 2)), np.full(300, height)]
    X = np.concatenate([_ground(rng, 400), top])
    xa, xb, kept = _visible(r, X)
    label = np.r_[np.zeros(400, int), np.ones(300, int)][kept]
    return _matches(xa, xb + 0.2 * rng.standard_normal(xb.shape)), label


def test_repeated_texture_copy_is_not_a_second_plane(rng):
    """Ground matches plus 150 matches of ground points to the view of a copy 0.6 m away (a tiled
    texture): the copy's homography is an elation with respect to the ground's, so one plane."""
    r = syn.rig(SIZE)
    X = _ground(rng, 400)
    copy = _ground(rng, 150)
    xa, xb, _ = _visible(r, X)
    ca, _, kept = _visible(r, copy)
    cb = syn.project(*r.cam_b, copy[kept] + [0.6, 0.3, 0.0])
    m = _matches(np.concatenate([xa, ca]), np.concatenate([xb, cb]) + 0.2 * rng.standard_normal((len(xa) + len(ca), 2)))
    assert len(ca) > 60
    options = MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5))
    planes = fit_planes(m, options)
    assert len(planes) == 1
    is_copy = np.r_[np.zeros(len(xa), bool), np.ones(len(ca), bool)]
    assert np.mean(planes.repeated[is_copy]) > 0.95 and not planes.repeated[~is_copy].any()
    assert not planes.off_plane[~is_copy].sum() > 0.05 * len(xa)
    assert len(fit_planes(m, options, e_a=_true_epipole_a(r))) == 1


def test_parallel_plane_needs_the_epipole_when_cameras_are_at_equal_heights(rng):
    r = _equal_heights_rig()
    m, label = _slab_scene(rng, r, 0.4)
    options = MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5))
    # Without the epipole the slab is indistinguishable from a shifted texture copy (mu = 1) ...
    assert len(fit_planes(m, options)) == 1
    # ... with it, the homology's vertex is the epipole and the slab is kept.
    planes = fit_planes(m, options, e_a=_true_epipole_a(r))
    assert len(planes) == 2
    assert {np.bincount(label[p.inliers]).argmax() for p in planes} == {0, 1}


def _along_the_wall_rig() -> syn.Rig:
    """Two cameras at one height and one distance from the wall y = 1.2: the baseline runs
    parallel to the ground and to the wall, so their homographies differ by an elation."""
    f = 0.9 * SIZE[0]
    return syn.Rig(syn.look_at(np.array([-0.6, -2.8, 2.0]), np.array([-0.2, 0.0, 0.3]), f, SIZE),
                   syn.look_at(np.array([0.6, -2.8, 2.0]), np.array([0.2, 0.0, 0.3]), f, SIZE), SIZE)


def _ground_and_wall(rng, r: syn.Rig):
    """Matches on the ground (y < 1.2) and on the wall y = 1.2 behind it: (matches, labels 0/1)."""
    ground = np.c_[rng.uniform(-1.5, 1.5, 500), rng.uniform(-1.5, 1.2, 500), np.zeros(500)]
    wall = np.c_[rng.uniform(-1.5, 1.5, 300), np.full(300, 1.2), rng.uniform(0.0, 1.5, 300)]
    xa, xb, kept = _visible(r, np.concatenate([ground, wall]))
    label = np.r_[np.zeros(500, int), np.ones(300, int)][kept]
    return _matches(xa, xb + 0.2 * rng.standard_normal(xb.shape)), label


def _wall_homography(r: syn.Rig) -> np.ndarray:
    """H_ab of the wall y = 1.2 from the plane-to-image maps of (x, z) on it."""
    def G(cam):
        K, R, t = cam
        return K @ np.column_stack([R[:, 0], R[:, 2], R[:, 1] * 1.2 + t])
    return G(r.cam_b) @ np.linalg.inv(G(r.cam_a))


def test_the_axis_of_two_planes_is_where_they_meet():
    """The homology of the ground and the wall fixes the image of their junction y = 1.2, z = 0."""
    r = syn.rig(SIZE)
    w = homology_axis(syn.ground_homography(r), _wall_homography(r))
    junction = syn.project(*r.cam_a, np.c_[np.linspace(-1, 1, 5), np.full(5, 1.2), np.zeros(5)])
    lines = np.c_[junction, np.ones(5)] @ w / np.linalg.norm(w[:2])
    assert np.max(np.abs(lines)) < 1e-6


def test_a_wall_along_the_baseline_is_a_second_plane(rng):
    """Ground and wall seen by cameras that move along the wall: the relation of their
    homographies is an elation (mu = 1), as a repeated-texture copy's is, but the axis runs
    between the two planes' matches, so both planes are found."""
    r = _along_the_wall_rig()
    mu, _, _ = homology_invariant(syn.ground_homography(r), _wall_homography(r))
    assert abs(mu - 1.0) < 1e-6
    m, label = _ground_and_wall(rng, r)
    planes = fit_planes(m, MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5)))
    assert len(planes) == 2 and not planes.repeated.any()
    assert {np.bincount(label[p.inliers]).argmax() for p in planes} == {0, 1}
    for plane in planes:
        members = label[plane.inliers]
        assert np.mean(members == np.bincount(members).argmax()) > 0.97


def test_a_repeated_texture_copy_does_not_meet_its_plane(rng):
    """On the same rig, a copy of the ground's texture 0.5 m along the baseline gives an elation
    too, but its matches lie on the ground's side of the axis: it is still no plane."""
    r = _along_the_wall_rig()
    m, label = _ground_and_wall(rng, r)
    copy = np.c_[rng.uniform(-1.5, 1.5, 200), rng.uniform(-1.5, 1.0, 200), np.zeros(200)]
    ca, _, kept = _visible(r, copy)
    cb = syn.project(*r.cam_b, copy[kept] + [0.5, 0.0, 0.0])
    matches = _matches(np.concatenate([m.xy_a, ca]), np.concatenate([m.xy_b, cb]))
    is_copy = np.r_[np.zeros(len(m.xy_a), bool), np.ones(len(ca), bool)]
    assert len(ca) > 80
    planes = fit_planes(matches, MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5)))
    assert len(planes) == 2
    assert np.mean(planes.repeated[is_copy]) > 0.95 and not planes.repeated[~is_copy].any()
    ground = [p for p in planes if np.bincount(label[p.inliers[:len(label)]]).argmax() == 0][0]
    H_copy = fit_plane_homography(_matches(ca, cb), HomographyOptions(threshold_px=1.5)).H_ab
    assert not meet_between(ground.H_ab, H_copy, m.xy_a[ground.inliers[:len(label)]], ca)


def test_parallel_plane_from_cameras_at_different_heights(rng):
    r = syn.rig(SIZE)      # cameras 2.2 m and 1.9 m above the ground
    m, label = _slab_scene(rng, r, 0.5)
    planes = fit_planes(m, MultiPlaneOptions(homography=HomographyOptions(threshold_px=1.5)))
    assert len(planes) == 2


def test_homology_invariant_of_two_physical_planes():
    """mu = rho_k / rho_1 (docs/geometry.md §5) and the vertex is the epipole, for the ground and a slab z = 0.5."""
    r = syn.rig(SIZE)
    H_1 = syn.ground_homography(r)
    lift = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0.0]])   # (x, y, 1) -> (x, y, z=0.5, 1)
    lift[2, 2], lift[3, 2] = 0.5, 1.0

    def G(cam):
        K, R, t = cam
        return K @ np.c_[R, t] @ lift
    H_k = G(r.cam_b) @ np.linalg.inv(G(r.cam_a))
    mu, vertex, split = homology_invariant(H_1, H_k)
    assert split < 1e-9
    h_a, h_b = r.centre("a")[2], r.centre("b")[2]
    rho_1, rho_k = h_b / h_a, (h_b - 0.5) / (h_a - 0.5)
    assert mu == pytest.approx(rho_k / rho_1, rel=1e-9)
    e_a = _true_epipole_a(r)
    assert abs(abs(vertex @ e_a) - 1.0) < 1e-9


def test_fit_planes_fails_without_any_plane(rng):
    xa = rng.uniform(0, 600, (100, 2))
    result = fit_planes(_matches(xa, rng.uniform(0, 600, (100, 2))))
    assert isinstance(result, Failed)


def _true_epipole(r: syn.Rig) -> np.ndarray:
    K, R, t = r.cam_b
    e = K @ (R @ r.centre("a") + t)
    return e / np.linalg.norm(e)


def _line_angle_deg(e1: np.ndarray, e2: np.ndarray, points: np.ndarray) -> float:
    """Largest angle between epipolar lines through (N, 2) points towards e1 and towards e2."""
    def directions(e):
        d = e[:2] - points * e[2]   # direction from p to e (homogeneous-safe)
        return d / np.linalg.norm(d, axis=1, keepdims=True)
    cos = np.abs((directions(e1) * directions(e2)).sum(axis=1))
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())


@pytest.mark.parametrize("rectified", [False, True])
def test_epipole_ransac_with_outliers(rectified):
    """Over ten draws (25% outliers at known indices, 0.2 px noise), the epipolar lines stay
    within a fraction of a degree of the truth and the outliers are rejected."""
    angles = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        r = syn.rig(SIZE, rectified=rectified)
        H_ab = syn.ground_homography(r)
        xa, xb, _ = _visible(r, _object_points(rng, 200))
        xb = xb + 0.2 * rng.standard_normal(xb.shape)
        xa, xb, out = _with_outliers(rng, xa, xb, 0.25)
        fit = fit_epipole_robust(H_ab, xa, xb, EpipoleOptions(threshold_px=1.0))
        assert fit, fit
        e_true = _true_epipole(r)
        if rectified:
            assert abs(e_true[2]) < 1e-9        # the rig really has its epipole at infinity
        grid = np.array([[x, y] for x in (0, 320, 639) for y in (0, 240, 479)], float)
        angles.append(_line_angle_deg(fit.e_b, e_true, grid))
        assert np.mean(fit.inliers[out]) < 0.05
        assert np.mean(fit.inliers[~out]) > 0.9
    assert np.mean(angles) < 0.25 and np.max(angles) < 0.6


def test_epipole_fails_without_parallax(rng):
    r = syn.rig(SIZE)
    xa, xb, _ = _visible(r, _ground(rng, 100))
    fit = fit_epipole_robust(syn.ground_homography(r), xa, xb)
    assert isinstance(fit, Failed) and "parallax" in fit.reason


def _stamp(img: np.ndarray, xy: np.ndarray, pattern: np.ndarray) -> None:
    x, y = np.rint(xy).astype(int)
    h = pattern.shape[0] // 2
    img[y - h:y + h + 1, x - h:x + h + 1] = pattern


def _pattern(rng) -> np.ndarray:
    return np.kron(rng.integers(0, 256, (5, 5)), np.ones((3, 3))).astype(np.uint8)


def test_guided_matching_along_epipolar_lines(rng):
    """Each object corner carries a unique pattern in both views; B also holds, for each corner,
    a different pattern on its epipolar line and a copy of its own pattern far off the line."""
    r = syn.rig(SIZE)
    H_ab = syn.ground_homography(r)
    e_b = _true_epipole(r)
    X = np.c_[rng.uniform(-0.6, 0.6, (200, 2)), rng.uniform(0.3, 1.0, 200)]
    xa_all, xb_all, _ = _visible(r, X)
    xa, xb, line_decoys, far_decoys, stamped_a, stamped_b = [], [], [], [], [], []
    for pa, pb in zip(xa_all, xb_all):   # keep corners whose stamps (and decoys) do not overlap
        along = e_b[:2] - pb * e_b[2]
        along = along / np.linalg.norm(along)
        on_line, off_line = pb + 25 * along, pb + 40 * np.array([-along[1], along[0]])
        new_b = [pb, on_line, off_line]
        if any(np.linalg.norm(q - s) < 20 for q in new_b for s in stamped_b) or \
                any(np.linalg.norm(pa - s) < 20 for s in stamped_a):
            continue
        if min(q.min() for q in new_b) < 10 or max((q - [SIZE[0] - 10, SIZE[1] - 10]).max() for q in new_b) > 0:
            continue
        xa.append(pa)
        xb.append(pb)
        line_decoys.append(on_line)
        far_decoys.append(off_line)
        stamped_a.append(pa)
        stamped_b.extend(new_b)
        if len(xa) == 10:
            break
    assert len(xa) == 10
    img_a = rng.integers(100, 110, SIZE[::-1]).astype(np.uint8)
    img_b = img_a.copy()
    for pa, pb, on_line, off_line in zip(xa, xb, line_decoys, far_decoys):
        pattern = _pattern(rng)
        _stamp(img_a, pa, pattern)
        _stamp(img_b, pb, pattern)
        _stamp(img_b, off_line, pattern)
        _stamp(img_b, on_line, _pattern(rng))
    corners_b = np.rint(np.concatenate([xb, line_decoys, far_decoys]))
    shuffle = rng.permutation(len(corners_b))
    m = guided_corner_matches(img_a, img_b, np.rint(xa), corners_b[shuffle], H_ab, e_b,
                              GuidedOptions(max_line_distance_px=2.0, patch_radius=7))
    assert len(m) == len(xa)
    assert np.array_equal(shuffle[m.idx_b], m.idx_a)   # true partner k sits at row k of corners_b
    assert np.all(m.score > 0.9)


@pytest.mark.parametrize("cls,bad,match", [(HomographyOptions, dict(method="lmeds"), "magsac"),
                                           (HomographyOptions, dict(threshold_px=0), "threshold_px"),
                                           (MultiPlaneOptions, dict(min_support=1.5), "min_support"),
                                           (EpipoleOptions, dict(min_inliers=1), "min_inliers"),
                                           (GuidedOptions, dict(patch_radius=0), "patch_radius")])
def test_bad_robust_options_raise(cls, bad, match):
    with pytest.raises(ValueError, match=match):
        cls(**bad)
