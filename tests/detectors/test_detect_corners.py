"""Shi-Tomasi/Harris corners in a mask and the fewest-vertex silhouette polygon."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from detectors.corners import CornerOptions, detect_corners, fit_polygon, hausdorff_to_polygon, mask_boundary
from shadow.failure import Failed


def _inside(poly: np.ndarray, shape=(200, 240)) -> np.ndarray:
    """(H, W) bool: pixel centres inside the polygon (exact even-odd crossing test)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    inside = np.zeros(shape, bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        if y0 == y1:
            continue
        crosses = (yy >= min(y0, y1)) & (yy < max(y0, y1))
        x_at = x0 + (yy - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (xx < x_at)
    return inside


def _vertex_errors(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(found[:, None] - truth[None], axis=2).min(axis=1)


# A binary mask quantises an edge that runs along a pixel axis (or the diagonal) to the
# nearest half pixel: its vertices can be off by up to 0.5 px per axis. Oblique edges
# cross many pixel rows, so the line fit averages the staircase out.
@pytest.mark.parametrize("angle,max_error", [(17.0, 0.15), (33.0, 0.15), (71.0, 0.15), (0.0, 0.71), (45.0, 0.71)])
def test_rotated_rectangle_gives_four_accurate_vertices(angle, max_error):
    truth = cv2.boxPoints(((120.3, 97.8), (110.0, 60.0), angle)).astype(np.float64)
    poly = fit_polygon(_inside(truth), tol_px=1.0)
    assert poly, poly
    assert len(poly.vertices) == 4
    assert poly.hausdorff_px <= 1.0
    assert _vertex_errors(poly.vertices, truth).max() < max_error


def test_l_shape_gives_six_vertices():
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    L = np.array([[0, 0], [120, 0], [120, 50], [50, 50], [50, 120], [0, 120]], float) - 60
    truth = L @ np.array([[c, -s], [s, c]]).T + [120.3, 99.6]
    poly = fit_polygon(_inside(truth))
    assert len(poly.vertices) == 6
    assert _vertex_errors(poly.vertices, truth).max() < 0.15


def test_disc_needs_many_vertices_and_stays_within_tolerance():
    yy, xx = np.mgrid[0:200, 0:240]
    disc = (xx - 120.2) ** 2 + (yy - 99.7) ** 2 < 70.0 ** 2
    poly = fit_polygon(disc, tol_px=1.0)
    # a chord of a radius-70 circle stays within 1 px for an arc of 2 acos(69/70) ~ 0.34 rad: >= 19 sides
    assert 19 <= len(poly.vertices) <= 30
    assert hausdorff_to_polygon(mask_boundary(disc), poly.vertices) <= 1.0


def test_empty_mask_fails_with_reason():
    result = fit_polygon(np.zeros((50, 60), bool))
    assert isinstance(result, Failed) and "empty" in result.reason


def test_boundary_is_the_area_outline_of_the_pixels():
    mask = np.zeros((20, 30), bool)
    mask[5:10, 8:20] = True                        # pixel centres x 8..19, y 5..9
    b = mask_boundary(mask)
    assert b[:, 0].min() == pytest.approx(7.5) and b[:, 0].max() == pytest.approx(19.5)
    assert b[:, 1].min() == pytest.approx(4.5) and b[:, 1].max() == pytest.approx(9.5)


def _rendered_box(angle: float) -> tuple[np.ndarray, np.ndarray]:
    """A dark quadrilateral on a bright background, box-filtered x8 (anti-aliased), and its corners."""
    truth = cv2.boxPoints(((120.3, 97.8), (100.0, 60.0), angle)).astype(np.float64)
    S = 8
    hi = np.full((200 * S, 240 * S), 200, np.uint8)
    cv2.fillPoly(hi, [np.round((truth + 0.5) * S * 16 - 0.5 * 16).astype(np.int32)], 40, shift=4)
    return hi.reshape(200, S, 240, S).mean(axis=(1, 3)).astype(np.uint8), truth


@pytest.mark.parametrize("harris", [False, True])
def test_corners_of_a_rendered_box_inside_its_mask(harris):
    img, truth = _rendered_box(23.0)
    mask = cv2.dilate(_inside(truth).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    corners = detect_corners(img, mask, CornerOptions(max_corners=4, harris=harris, min_distance_px=10))
    assert len(corners) == 4
    assert _vertex_errors(corners, truth).max() < 0.6


def test_no_corners_outside_the_mask():
    img, truth = _rendered_box(23.0)
    mask = np.zeros(img.shape, bool)
    mask[:20, :20] = True
    assert detect_corners(img, mask).shape == (0, 2)


@pytest.mark.parametrize("bad,match", [(dict(block_size=4), "block_size"), (dict(quality_level=0.0), "quality_level"),
                                       (dict(max_corners=0), "max_corners")])
def test_bad_corner_options_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        CornerOptions(**bad)


def test_hausdorff_with_a_limit_is_exact_below_it_and_over_it_above():
    """The fit search asks only "within the tolerance?"; with a limit the distance is exact
    when it is within it and some value over the limit when it is not."""
    from detectors.corners import _Boundary

    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    boundary = _Boundary(np.c_[50 + 20 * np.cos(t), 50 + 20 * np.sin(t)], step_px=0.25)
    for poly in (np.array([[30.0, 30], [70, 30], [70, 70], [30, 70]]),  # the circle's square: 8.3 px off
                 50 + 20 * np.c_[np.cos(t[::10]), np.sin(t[::10])]):  # a 40-gon: 0.06 px off
        exact = boundary.hausdorff(poly)
        for limit in (0.1, 1.0, 10.0):
            got = boundary.hausdorff(poly, limit)
            assert got == exact if exact <= limit else got > limit


def test_coarse_to_fine_backward_half_is_the_largest_sample_distance():
    """The outline-to-boundary half searches every 4th sample first and the rest only where
    the Lipschitz bound could beat the largest so far: the same maximum as searching all."""
    from detectors.corners import _Boundary, _densify, outline_distance

    rng = np.random.default_rng(7)
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    ring = np.c_[60 + 25 * np.cos(t), 60 + 18 * np.sin(t)] + rng.normal(0, 0.3, (300, 2))
    boundary = _Boundary(ring, step_px=0.25)
    for k in (5, 8, 13, 30):
        poly = ring[:: 300 // k] + rng.normal(0, 1.0, (len(ring[:: 300 // k]), 2))
        samples = _densify(poly, 0.25)
        brute = boundary.tree.query(samples)[0].max()
        forward = outline_distance(ring, poly).max()
        assert boundary.hausdorff(poly) == max(forward, brute)


def test_the_largest_sample_distance_in_the_last_run_is_found_too():
    """The coarse-to-fine search's last run wraps round to the first sample. Here the outline's
    farthest sample from the boundary is its last vertex, 0.5 px outside a circle, between the
    last searched sample and the first: the coarse samples alone give 0.37 px."""
    from detectors.corners import COARSE, _Boundary, _densify, outline_distance

    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    ring = np.c_[50 + 20 * np.cos(t), 50 + 20 * np.sin(t)]
    boundary = _Boundary(ring, step_px=0.25)
    a = np.linspace(0, 2 * np.pi, 102, endpoint=False)
    poly = np.vstack([np.c_[50 + 20 * np.cos(a), 50 + 20 * np.sin(a)], 50 + 20.5 * np.array([np.cos(-0.02), np.sin(-0.02)])])
    samples = _densify(poly, 0.25)
    distances = boundary.tree.query(samples)[0]
    far = int(np.argmax(distances))
    assert far > (len(samples) - 1) // COARSE * COARSE and far % COARSE  # in the last run, not searched coarsely
    assert distances[far] > outline_distance(ring, poly).max()  # the backward half decides
    assert boundary.hausdorff(poly) == distances[far]


def test_polygons_scored_together_get_the_numbers_each_gets_alone():
    """fit_polygon refines and scores the starts' polygons of each search step together
    (_Polygons); every polygon's vertices and distance are those it gets on its own, to the
    bit, including one whose refinement gives up (an edge too short for 3 run points)."""
    from detectors.corners import _Boundary, _Polygons, _refine_many, _refine_vertices

    rng = np.random.default_rng(3)
    t = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    ring = np.c_[80 + 30 * np.cos(t), 70 + 22 * np.sin(t)] + rng.normal(0, 0.2, (500, 2))
    boundary = _Boundary(ring, step_px=0.25)
    polys = [ring[:: 500 // k] + rng.normal(0, 0.5, (len(ring[:: 500 // k]), 2)) for k in (4, 7, 12, 25)]
    polys.append(np.array([[50.0, 70.0], [50.5, 70.2], [110.0, 70.0], [80.0, 92.0]]))  # a 0.5 px edge
    alone = [_refine_vertices(ring, q) for q in polys]
    assert alone[-1] is polys[-1]
    together = _refine_many(ring, _Polygons.of(polys), polys)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(alone, together)) and together[-1] is polys[-1]
    for limit in (np.inf, 1.0, 3.0):
        assert boundary.hausdorff_many(_Polygons.of(together), limit) == [boundary.hausdorff(q, limit) for q in together]


def test_mask_boundaries_are_those_of_the_whole_image():
    """mask_boundary traces the mask's bounding box only: the same iso-line, point for point,
    as tracing the whole image, also for masks against the border."""
    import skimage.measure

    rng = np.random.default_rng(4)
    for _ in range(30):
        mask = np.zeros((int(rng.integers(5, 80)), int(rng.integers(5, 80))), np.uint8)
        cv2.fillPoly(mask, [rng.integers(-10, 90, (int(rng.integers(3, 7)), 2)).astype(np.int32)], 1)
        if not mask.any():
            continue
        contours = skimage.measure.find_contours(np.pad(mask > 0, 1).astype(float), 0.5)
        area = lambda c: abs(np.dot(c[:, 0], np.roll(c[:, 1], 1)) - np.dot(c[:, 1], np.roll(c[:, 0], 1)))  # noqa: E731
        want = max(contours, key=area)[:, ::-1] - 1.0
        want = want[:-1] if np.allclose(want[0], want[-1]) else want
        assert np.array_equal(mask_boundary(mask > 0), want)


def test_vertex_refinement_meets_the_edges_lines():
    """Each refined vertex is the meet of lines fitted to the boundary runs of its two edges:
    a square's boundary with rounded corners gives its true corners back."""
    from detectors.corners import _refine_vertices

    mask = np.zeros((80, 80), np.uint8)
    cv2.rectangle(mask, (20, 15), (60, 55), 1, -1)
    boundary = mask_boundary(cv2.GaussianBlur(mask * 255, (0, 0), 1.0) > 127)
    rough = np.array([[19.0, 15.0], [61.0, 14.0], [61.0, 56.0], [19.0, 55.0]])  # off by about a pixel
    refined = _refine_vertices(boundary, rough)
    truth = np.array([[19.5, 14.5], [60.5, 14.5], [60.5, 55.5], [19.5, 55.5]])  # the pixels' area outline
    assert np.abs(refined - truth).max() < 0.15


def test_outline_distance_is_the_distance_to_the_nearest_edge():
    from detectors.corners import outline_distance

    square = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10]])
    points = np.array([[5.0, -3], [13, 14], [5, 5], [-1, 5], [10, 5]])
    assert np.allclose(outline_distance(points, square), [3, 5, 5, 1, 0])


def test_per_view_keeps_the_order_and_raises_what_a_view_raised():
    from detectors.parallel import per_view

    assert per_view(lambda x, y: x * y, (2, 3), (4, 5)) == (6, 20)
    assert per_view(lambda x: x + 1, (1,)) == (2,)

    def fail(view):
        if view == "b":
            raise ValueError("view b is broken")
        return view

    with pytest.raises(ValueError, match="view b"):
        per_view(fail, ("a",), ("b",))


def test_vertex_refinement_equals_the_per_edge_svd_fit(rng):
    """The edges' lines from their runs' scatter matrices, all at once, are the total-least-squares
    lines of an SVD per edge: the same vertices on a noisy irregular polygon."""
    from detectors.corners import _refine_vertices

    truth = np.array([[20.0, 18.0], [70.0, 12.0], [88.0, 50.0], [52.0, 80.0], [15.0, 60.0]])
    mask = np.zeros((100, 100), np.uint8)
    cv2.fillPoly(mask, [np.rint(truth).astype(np.int32)], 1)
    boundary = mask_boundary(mask > 0) + 0.05 * rng.standard_normal((len(mask_boundary(mask > 0)), 2))
    rough = truth + rng.uniform(-1.0, 1.0, truth.shape)

    def per_edge(boundary, poly, trim_px=1.5):
        lines = []
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            u = (q - p) / np.linalg.norm(q - p)
            rel = boundary - p
            along, across = rel @ u, np.abs(u[0] * rel[:, 1] - u[1] * rel[:, 0])
            pts = boundary[(along > trim_px) & (np.linalg.norm(q - p) - along > trim_px) & (across < 2.0)]
            mean = pts.mean(axis=0)
            normal = np.linalg.svd(pts - mean, full_matrices=False)[2][1]
            lines.append([normal[0], normal[1], -normal @ mean])
        meets = np.cross(np.roll(lines, 1, axis=0), lines)
        return meets[:, :2] / meets[:, 2:]

    assert np.abs(_refine_vertices(boundary, rough) - per_edge(boundary, rough)).max() < 1e-9
