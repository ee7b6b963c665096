"""The shadow of a dense sheet, one epipolar line at a time (shadow.sheet), against ray-cast truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.evaluate import score_visibility
from pipeline.synthetic import make_scene, surface_gamma, truth_visibility, view_inputs
from shadow.sheet import (
    SheetView,
    _covered,
    epipolar_grid,
    hidden_below,
    light_taus,
    other_gamma_scale,
    shadow_columns,
    sheet_visibility,
    with_parallax_columns,
)
from shadow.trajectory import tau_from_mu

SIZE = (320, 240)


def _on_grid(grid, image: np.ndarray, fill):
    xi, yi = np.rint(grid.map_x).astype(int), np.rint(grid.map_y).astype(int)
    h, w = image.shape
    ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.full(grid.map_x.shape, fill, dtype=image.dtype)
    out[ok] = image[yi[ok], xi[ok]]
    return out


def _on_image(grid, values: np.ndarray, shape) -> np.ndarray:
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    row, col = grid.coordinates(np.stack([xs.ravel(), ys.ravel()], 1).astype(float))
    ri, ci = np.rint(row).astype(int), np.rint(col).astype(int)
    ok = (ri >= 0) & (ri < values.shape[0]) & (ci >= 0) & (ci < values.shape[1])
    out = np.ones(h * w, np.float32)
    out[ok] = values[ri[ok], ci[ok]]
    return out.reshape(h, w)


def _sheet_of_truth(kind: str, view: int, lights: int = 32, wall: bool = False):
    """The true gamma's sheet (object pixels) shaded on the floor, and on plane 1 with ``wall``."""
    scene = make_scene(kind, 1, size=SIZE)
    geom, _, _ = view_inputs(scene, view)
    labels, gamma = surface_gamma(scene, view, geom)
    f = geom.frame
    grid = with_parallax_columns(epipolar_grid(labels.shape, f.e_own, 0.0), labels.shape, f.e_own)
    g, lab = _on_grid(grid, gamma, np.nan), _on_grid(grid, labels, -1)
    planes = ((lab == 1, f.plane_v[1]),) if wall else ()
    vis = sheet_visibility(grid, g, lab == -2, lab == 0, light_taus((0.0, 1.0), lights, f.rho),
                           0.05 * np.nanmax(gamma), planes, f.rho)
    return scene, labels, _on_image(grid, vis, labels.shape)


@pytest.mark.parametrize("kind", ["box", "rectified", "two_boxes"])
def test_the_true_sheet_casts_the_true_shadow(kind):
    """Only the far sides that the view does not see are missing: IoU >= 0.9, MAE <= 0.05
    (measured 0.93-0.98 and 0.021-0.038 on these scenes, 32 lights)."""
    scene, labels, vis = _sheet_of_truth(kind, 0)
    truth = truth_visibility(scene, 0)
    score = score_visibility(np.where(labels == 0, vis, 1.0), truth)
    assert score["iou_shadow"] >= 0.9 and score["mae_shadow"] <= 0.05


def test_shadow_columns_follow_the_closed_form():
    """On a row, the shadow of (x, gamma) is x - tau gamma e_own, at every tau."""
    scene = make_scene("box", 1, size=SIZE)
    geom, _, _ = view_inputs(scene, 0)
    f = geom.frame
    grid = with_parallax_columns(epipolar_grid((240, 320), f.e_own, 0.0), (240, 320), f.e_own)
    xy = np.array([[100.0, 120.0], [200.0, 60.0]])
    gamma = np.array([0.1, 0.25])
    _, col = grid.coordinates(xy)
    for tau in (0.0, 0.3, 1.0):
        cols, real = shadow_columns(grid, col, gamma, tau)
        s = np.c_[xy, np.ones(2)] - tau * gamma[:, None] * f.e_own
        s = s[:, :2] / s[:, 2:3]
        np.testing.assert_allclose(grid.coordinates(s)[1], cols, atol=1e-6)
        np.testing.assert_allclose(grid.positions(xy, cols), s, atol=1e-6)
        assert real.all()


def test_a_point_above_the_light_casts_nothing():
    grid = epipolar_grid((10, 50), np.array([500.0, 5.0, 1.0]), 0.0)
    _, real = shadow_columns(grid, np.array([10.0]), np.array([2.0]), 1.0)  # 1 - tau gamma e3 < 0
    assert not real.any()


def test_no_occluder_means_full_light():
    grid = epipolar_grid((20, 30), np.array([1.0, 0.0, 0.0]), 0.0)
    shape = grid.map_x.shape
    vis = sheet_visibility(grid, np.zeros(shape), np.zeros(shape, bool), np.ones(shape, bool), light_taus((0, 1), 8, 1),
                           0.1)
    assert (vis == 1).all()


def test_covered_marks_cell_centres_inside_intervals():
    cov = _covered(np.array([0, 0, 1]), np.array([0.5, 3.0, -2.0]), np.array([2.0, 3.2, 0.4]), 2, 5)
    np.testing.assert_array_equal(cov, [[False, True, True, True, False], [True, False, False, False, False]])


def test_light_taus_are_midpoints_in_mu():
    np.testing.assert_allclose(light_taus((0.0, 1.0), 4, 2.0), tau_from_mu([0.125, 0.375, 0.625, 0.875], 2.0))


def test_shapes_must_agree():
    grid = epipolar_grid((20, 30), np.array([1.0, 0.0, 0.0]), 0.0)
    with pytest.raises(ValueError, match="one shape"):
        sheet_visibility(grid, np.zeros((3, 3)), np.zeros((4, 4), bool), np.zeros((4, 4), bool), [0.5], 0.1)


@pytest.mark.parametrize("view", [0, 1])
def test_the_sheet_shades_a_second_receiving_plane(view):
    """A box before a wall: the wall receives the shadow through the frame's central projection
    onto its plane (IoU 0.12 / 0.11 with the floor alone shaded; measured 0.956 / 0.931)."""
    scene, labels, vis = _sheet_of_truth("wall", view, wall=True)
    score = score_visibility(np.where(np.isin(labels, [0, 1]), vis, 1.0), truth_visibility(scene, view))
    assert score["iou_shadow"] >= 0.9 and score["mae_shadow"] <= 0.07


def test_columns_on_the_base_plane_are_the_closed_form():
    scene = make_scene("box", 1, size=SIZE)
    geom, _, _ = view_inputs(scene, 0)
    f = geom.frame
    grid = with_parallax_columns(epipolar_grid((240, 320), f.e_own, 0.0), (240, 320), f.e_own)
    row, col = np.array([10.0, 120.0]), np.array([40.0, 200.0])
    gamma = np.array([0.1, 0.2])
    mu, rho = 0.4, 1.3
    from shadow.sheet import columns_on_plane

    on_plane, real = columns_on_plane(grid, row, col, gamma, np.zeros(3), mu, rho)
    closed, _ = shadow_columns(grid, col, gamma, float(tau_from_mu(mu, rho)))
    np.testing.assert_allclose(on_plane, closed, atol=1e-6)
    assert real.all()


@pytest.mark.parametrize("e_own", [[900.0, 200.0, 1.0], [150.0, 120.0, 1.0], [1.0, 0.05, 0.0]],
                         ids=["epipole outside", "epipole inside", "epipole at infinity"])
def test_columns_on_a_plane_are_the_central_projection(e_own):
    """The per-light closed form (a distance scaled about the epipole, or a shift along parallel
    lines) against the frame's central projection ``(N.L) X - (N.X) L`` of docs/geometry.md §2."""
    from shadow.projective import homogeneous
    from shadow.sheet import columns_on_plane

    e = np.asarray(e_own)
    grid = with_parallax_columns(epipolar_grid((240, 320), e, 0.0), (240, 320), e)
    rng = np.random.default_rng(3)
    row, col = rng.uniform(0, grid.map_x.shape[0] - 1, 500), rng.uniform(0, grid.map_x.shape[1] - 1, 500)
    gamma = rng.uniform(0.0, 0.01, 500)
    v = np.array([1e-5, -2e-5, 0.002])
    for mu, rho in ((0.3, 1.0), (0.8, 1.4), (1.0, 0.7)):
        xh = homogeneous(grid.point(row, col))
        nl = (1.0 - mu + mu * rho) - mu * rho * float(v @ grid.epipole)
        nx = gamma - xh @ v
        s = nl * xh - (nx * mu * rho)[:, None] * grid.epipole[None, :]
        want_real = (nx > 0) & (nl > 0) & (s[:, 2] > 0)
        want = grid.coordinates(s[want_real, :2] / s[want_real, 2:])[1]
        got, real = columns_on_plane(grid, row, col, gamma, v, mu, rho)
        np.testing.assert_array_equal(real, want_real)
        assert 0.2 < real.mean()
        np.testing.assert_allclose(got[real], want, atol=1e-6)


def _true_sheet_view(scene, view: int):
    """A view's true sheet (object pixels with their true gamma) as a :class:`SheetView`, and
    its grid's receiving cells and labels."""
    geom, _, _ = view_inputs(scene, view)
    labels, gamma = surface_gamma(scene, view, geom)
    f = geom.frame
    grid = with_parallax_columns(epipolar_grid(labels.shape, f.e_own, 0.0), labels.shape, f.e_own)
    g, lab = _on_grid(grid, gamma, np.nan), _on_grid(grid, labels, -1)
    return SheetView(grid, lab == -2, g, f, np.eye(3)), lab, labels


def test_the_other_frame_gives_the_same_points_gamma():
    """A sheet cell that both views see lands on the other view's sheet with the other
    frame's gamma of the same point (other_gamma_scale), to 2 % at the median."""
    scene = make_scene("cylinder", 1, size=SIZE)
    a, _, _ = _true_sheet_view(scene, 0)
    b, _, _ = _true_sheet_view(scene, 1)
    r, c = np.nonzero(a.occluder)
    x = np.c_[a.grid.point(r.astype(float), c.astype(float)), np.ones(len(r))]
    g = a.gamma[r, c]
    u = x @ a.frame.H.T + g[:, None] * a.frame.e_other
    orow, ocol = b.grid.coordinates(u[:, :2] / u[:, 2:])
    ri, ci = np.rint(orow).astype(int), np.rint(ocol).astype(int)
    ok = (ri >= 0) & (ri < b.occluder.shape[0]) & (ci >= 0) & (ci < b.occluder.shape[1])
    ok[ok] = b.occluder[ri[ok], ci[ok]]
    ratio = other_gamma_scale(a.frame, b.frame) * g[ok] / u[ok, 2] / b.gamma[ri[ok], ci[ok]]
    assert ok.mean() > 0.5
    assert abs(np.median(ratio) - 1.0) < 0.02


def _with_holes(view: SheetView, fraction: float, seed: int) -> SheetView:
    """``view`` with a random ``fraction`` of its sheet cells lost, as a matcher loses them."""
    lost = np.random.default_rng(seed).random(view.occluder.shape) < fraction
    return replace(view, occluder=view.occluder & ~lost)


@pytest.mark.parametrize("kind", ["cylinder", "sphere", "box"])
def test_what_neither_view_sees_through_casts_a_shadow(kind):
    """The solid below each sheet cell that the other view cannot see (hidden_below) fills
    the shadow of a sheet with holes: with 30 % of both true sheets' cells lost, MAE falls
    by at least 0.03 (measured 0.175 -> 0.133, 0.122 -> 0.078, 0.118 -> 0.078 against
    0.038-0.059 whole); on the whole true sheets it changes by less than 0.005."""
    scene = make_scene(kind, 1, size=SIZE)
    a, lab, labels = _true_sheet_view(scene, 0)
    b, _, _ = _true_sheet_view(scene, 1)
    taus = light_taus((0.0, 1.0), 32, a.frame.rho)
    truth = truth_visibility(scene, 0)

    def mae(view: SheetView, solid) -> float:
        vis = sheet_visibility(view.grid, view.gamma, view.occluder, lab == 0, taus, 0.05 * np.nanmax(a.gamma), (),
                               a.frame.rho, solid)
        return score_visibility(np.where(labels == 0, _on_image(a.grid, vis, labels.shape), 1.0), truth)["mae_shadow"]

    assert abs(mae(a, hidden_below(a, b)) - mae(a, None)) < 0.005
    holed_a, holed_b = _with_holes(a, 0.3, 1), _with_holes(b, 0.3, 2)
    assert mae(holed_a, hidden_below(holed_a, holed_b)) <= mae(holed_a, None) - 0.03


def test_the_solid_ends_where_the_other_view_sees():
    """Where the other view shows no sheet, every ray is seen at once: no solid below any
    cell. Where it shows a sheet far above everything, the solid reaches the plane."""
    scene = make_scene("box", 1, size=SIZE)
    a, _, _ = _true_sheet_view(scene, 0)
    b, _, _ = _true_sheet_view(scene, 1)
    empty = hidden_below(a, SheetView(b.grid, np.zeros_like(b.occluder), b.gamma, b.frame, b.to_grid))
    np.testing.assert_allclose(empty[a.occluder], a.gamma[a.occluder], rtol=1e-6)
    assert np.isnan(empty[~a.occluder]).all()
    high = np.full(b.gamma.shape, 1e6)
    full = hidden_below(a, SheetView(b.grid, np.ones_like(b.occluder), high, b.frame, b.to_grid))
    np.testing.assert_allclose(full[a.occluder], 0.0, atol=1e-9)
