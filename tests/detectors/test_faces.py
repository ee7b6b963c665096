"""Faces of flat-shaded boxes, their corners matched across views, and the epipole from them.

The pictures are drawn from physical scenes (random cameras, a box on the ground):
each visible face is filled with a colour from its normal, as a diffuse surface under
an overcast sky looks, over a textured ground. Truth is the projected geometry.
"""

import cv2
import numpy as np
import pytest

from detectors.faces import (
    FaceOptions,
    Pairing,
    epipole_from_faces,
    face_pairings,
    face_polygons,
    merge_corners,
    pairings_for_epipole,
)
from detectors.silhouettes import transfer
from pipeline.synthetic import make_scene
from shadow.failure import Failed

SIZE = (480, 360)


def _ground_homography(scene):
    """A -> B for the plane z = 0, from the cameras: columns r1, r2, t of each camera."""
    Hs = [c.K @ np.c_[c.R[:, 0], c.R[:, 1], c.t] for c in scene.cameras]
    return Hs[1] @ np.linalg.inv(Hs[0])


def _draw(scene, view, rng):
    cam = scene.cameras[view]
    w, h = cam.size
    noise = rng.normal(128, 35, (h // 2, w // 2, 3))
    img = np.clip(cv2.resize(noise, (w, h), interpolation=cv2.INTER_NEAREST), 0, 255).astype(np.uint8)
    box = scene.objects[0]
    faces = []
    for f in box.faces:
        X = box.vertices[list(f)]
        n = np.cross(X[1] - X[0], X[2] - X[0])
        n /= np.linalg.norm(n)
        if n @ (X.mean(axis=0) - box.vertices.mean(axis=0)) < 0:
            n = -n
        if n @ (cam.centre - X[0]) <= 0:
            continue  # faces away from this camera
        shade = 0.45 + 0.5 * max(n[2], 0.0) + 0.15 * n[0]
        colour = tuple(int(c) for c in np.clip(np.array([40, 60, 200]) * shade, 0, 255))
        x = cam.project(X)
        cv2.fillPoly(img, [np.rint(x * 16).astype(np.int32)], colour, lineType=cv2.LINE_AA, shift=4)
        faces.append(x)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [cv2.convexHull(np.rint(cam.project(box.vertices)).astype(np.int32))], 1)
    return img, mask > 0, faces


@pytest.fixture(scope="module")
def box_pair():
    scene = make_scene("box", seed=3, size=SIZE)
    rng = np.random.default_rng(0)
    (img_a, mask_a, faces_a), (img_b, mask_b, faces_b) = (_draw(scene, v, rng) for v in (0, 1))
    H = _ground_homography(scene)
    e_b = np.append(scene.cameras[1].project(scene.cameras[0].centre[None])[0], 1.0)
    return scene, img_a, mask_a, faces_a, img_b, mask_b, faces_b, H, e_b / np.linalg.norm(e_b)


def _angle(e, f, centre):
    d1, d2 = e[:2] - centre * e[2], f[:2] - centre * f[2]
    return np.degrees(np.arccos(min(1.0, abs(d1 @ d2) / np.linalg.norm(d1) / np.linalg.norm(d2))))


def test_ground_homography_maps_base_corners(box_pair):
    scene, *_, H, _ = box_pair
    base = scene.objects[0].vertices[:4]
    xa, xb = (c.project(base) for c in scene.cameras)
    assert np.abs(transfer(H, xa) - xb).max() < 1e-6


def test_face_polygons_find_every_visible_face(box_pair):
    _, img_a, mask_a, faces_a, *_ = box_pair
    found = face_polygons(img_a, mask_a)
    assert len(found) == len(faces_a) == 3
    for truth in faces_a:  # each true face has a found polygon with a vertex near each of its corners
        errs = [np.linalg.norm(f.polygon[:, None] - truth[None], axis=2).min(axis=0).max() for f in found]
        assert min(errs) < 3.0  # watershed edges and the 3 px outline fit: corners to ~2 px


def test_epipole_from_faces_recovers_the_camera_centre(box_pair):
    _, img_a, mask_a, _, img_b, mask_b, _, H, e_true = box_pair
    pairings = face_pairings(face_polygons(img_a, mask_a), face_polygons(img_b, mask_b), H)
    assert pairings and all(isinstance(p, Pairing) for p in pairings)
    centre = np.argwhere(mask_b).mean(axis=0)[::-1]
    fit = epipole_from_faces(H, pairings, centre)
    assert not isinstance(fit, Failed), fit
    assert fit.support >= 4
    assert _angle(fit.e_b, e_true, centre) < 1.0
    assert fit.rival_support < fit.support


def test_matched_corners_are_the_box_corners(box_pair):
    scene, img_a, mask_a, _, img_b, mask_b, _, H, e_true = box_pair
    pairings = face_pairings(face_polygons(img_a, mask_a), face_polygons(img_b, mask_b), H)
    xa, xb = merge_corners(pairings_for_epipole(H, pairings, e_true))
    va, vb = (c.project(scene.objects[0].vertices) for c in scene.cameras)
    assert len(xa) >= 5
    for a, b in zip(xa, xb):  # every matched pair is one true vertex seen in both views
        k = int(np.argmin(np.linalg.norm(va - a, axis=1)))
        assert np.linalg.norm(va[k] - a) < 3.0 and np.linalg.norm(vb[k] - b) < 3.0


def test_no_faces_is_a_failure_not_a_guess():
    assert isinstance(epipole_from_faces(np.eye(3), [], np.zeros(2)), Failed)
    img = np.full((120, 160, 3), 128, np.uint8)
    mask = np.zeros((120, 160), bool)
    assert face_polygons(img, mask) == []


def test_merge_corners_averages_a_shared_corner():
    p1 = Pairing(0, 0, np.array([[0.0, 0], [10, 0]]), np.array([[5.0, 0], [15, 0]]), np.array([True, True]))
    p2 = Pairing(1, 0, np.array([[0.5, 0], [0, 10]]), np.array([[5.5, 0], [5, 10]]), np.array([True, True]))
    xa, xb = merge_corners([p1, p2])
    assert len(xa) == 3
    assert np.allclose(xa[0], [0.25, 0]) and np.allclose(xb[0], [5.25, 0])


@pytest.mark.parametrize("field, value", [("tol_px", 0.0), ("min_support", 2), ("min_face_px", 0),
                                          ("max_colour_diff", -1.0)])
def test_face_options_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        FaceOptions(**{field: value})


def test_silhouette_tangency_tells_the_true_epipole(box_pair):
    """Under the true epipole the silhouettes' epipolar tangents correspond; turned 20 degrees they do not."""
    from detectors.faces import tangent_residual_px
    from detectors.silhouettes import mask_hull

    _, _, mask_a, _, _, mask_b, _, H, e_true = box_pair
    hulls = [(mask_hull(mask_a), mask_hull(mask_b))]
    centre = np.argwhere(mask_b).mean(axis=0)[::-1]
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    d = e_true[:2] - centre * e_true[2]
    turned = np.array([*(centre * e_true[2] + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])), e_true[2]])
    assert tangent_residual_px(H, e_true, hulls) < 3.0  # two tangents, rasterised masks
    assert tangent_residual_px(H, turned, hulls) > 3 * tangent_residual_px(H, e_true, hulls) + 3.0


@pytest.mark.parametrize("roll", range(4))
def test_tangency_of_a_wide_silhouette_near_the_epipole(roll):
    """Seen from an epipole close by, a silhouette spans more than 90 degrees: the tangents must
    still be the extreme lines, wherever the outline starts."""
    from detectors.faces import tangent_residual_px

    square = np.roll(np.array([[0.0, 0], [100, 0], [100, 100], [0, 100]]), roll, axis=0)
    assert tangent_residual_px(np.eye(3), np.array([50.0, -10.0, 1.0]), [(square, square)]) < 1e-9
    assert tangent_residual_px(np.eye(3), np.array([50.0, 50.0, 1.0]), [(square, square)]) == np.inf


def test_a_tie_in_votes_goes_to_the_tighter_matching():
    """Two matchings of one face pair agree with the epipole: the one nearer its lines is chosen."""
    H = np.eye(3)
    e = np.array([1.0, 0.0, 0.0])  # epipolar lines horizontal
    xa = np.array([[0.0, 0], [10, 20], [20, 40]])
    exact = Pairing(0, 0, xa, xa + [30, 0], np.ones(3, bool))
    loose = Pairing(0, 0, xa, xa + [30, 2.5], np.ones(3, bool))
    assert pairings_for_epipole(H, [loose, exact], e)[0] is exact
    assert pairings_for_epipole(H, [exact, loose], e)[0] is exact


def test_flat_vertices_are_dropped_and_corners_kept():
    from detectors.faces import without_flat_vertices

    square = np.array([[0, 0], [50, 0], [50, 50], [0, 50]], float)
    bumpy = np.array([[0, 0], [20, 1.5], [50, 0], [50, 50], [25, 49.2], [0, 50]], float)
    assert np.array_equal(without_flat_vertices(bumpy, 3.0), square)
    assert np.array_equal(without_flat_vertices(square, 3.0), square)
    # a true corner, 8 px off the chord of its neighbours, stays
    pentagon = np.array([[0, 0], [25, -8], [50, 0], [50, 50], [0, 50]], float)
    assert np.array_equal(without_flat_vertices(pentagon, 3.0), pentagon)
    sliver = np.array([[0, 0], [50, 0], [25, 1]], float)  # would fall below 3 vertices: kept whole
    assert np.array_equal(without_flat_vertices(sliver, 3.0), sliver)


@pytest.mark.parametrize("angle", [0.0, 0.5])
def test_a_flat_vertex_on_a_short_side_is_dropped(angle):
    """A bulge 2.5 px off a 20 px side: cv2.approxPolyDP(closed) would keep it as its first split's end."""
    from detectors.faces import without_flat_vertices

    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    bulge = np.array([[0, 0], [100, 0], [102.5, 10], [100, 20], [0, 20]], float) @ rot.T
    assert np.allclose(without_flat_vertices(bulge, 3.0), np.delete(bulge, 2, axis=0))


def _noisy_box_faces(draw: int, noise_px: float = 1.2):
    """Faces of the seed-3 box with corners off by ``noise_px`` (sd): the top, and the two side
    faces that share a colour as one outline, B's with a spurious vertex on its bottom edge (a bump
    of the cut), as slab's merged sides show at some colour-model resolutions."""
    from detectors.faces import Face

    scene = make_scene("box", seed=3, size=SIZE)
    box = scene.objects[0]
    rng = np.random.default_rng(draw)
    va, vb = (c.project(box.vertices) for c in scene.cameras)
    a, b = va + rng.normal(0, noise_px, va.shape), vb + rng.normal(0, noise_px, vb.shape)
    d = b[2] - b[1]
    spur = b[1] + rng.uniform(0.2, 0.8) * d + rng.uniform(-2, 2) * np.array([-d[1], d[0]]) / np.linalg.norm(d)
    top, side = [4, 5, 6, 7], [0, 1, 2, 6, 5, 4]
    col_top, col_side = np.array([200.0, 120, 130]), np.array([100.0, 120, 130])
    fa = [Face(a[top], col_top), Face(a[side], col_side)]
    fb = [Face(b[top], col_top), Face(np.vstack([b[[0, 1]], spur, b[[2, 6, 5, 4]]]), col_side)]
    hull = lambda x: cv2.convexHull(x.astype(np.float32)).reshape(-1, 2).astype(float)  # noqa: E731
    e_b = np.append(scene.cameras[1].project(scene.cameras[0].centre[None])[0], 1.0)
    return fa, fb, _ground_homography(scene), vb.mean(axis=0), [(hull(a), hull(b))], e_b


def test_the_refit_never_loses_a_hypothesis_support():
    """The refit's wider first pass can let in a wrong matching of the other face (the spurious
    vertex matched to a true corner, far along the wrong line); its meet then drags the epipole
    off, and a refit that kept its last iterate instead of its best could end with no support at
    all (slab at detect.regions.grabcut_model_scale 0.3 or 0.4: "no face corners agree on an epipole")."""
    from detectors.faces import _Corners, _hypotheses, _refit

    opts = FaceOptions()
    found, errors = 0, []
    for draw in range(30):
        fa, fb, H, centre, hulls, e_true = _noisy_box_faces(draw)
        pairings = face_pairings(fa, fb, H)
        corners = _Corners(H, pairings)
        E = _hypotheses(H, pairings, 2000, np.random.default_rng(0))
        total = corners.support(E, opts.tol_px)
        top = np.argsort(-total, kind="stable")[:30]
        for k in top:
            e = _refit(H, corners, E[k], opts.tol_px)
            assert corners.support(e[None], opts.tol_px)[0] >= total[k]
        fit = epipole_from_faces(H, pairings, centre, hulls=hulls)
        if total.max() >= opts.min_support:  # a hypothesis with enough support is never lost
            assert not isinstance(fit, Failed), (draw, fit)
            assert fit.support >= total.max()
            found += 1
            errors.append(_angle(fit.e_b, e_true, centre))
    assert found >= 20
    assert np.median(errors) < 4.0  # 1.2 px corner noise on a 40 px box


def _two_boxes_with_lifted_base_corners(seed: int, along_px: float = 7.0, off_px: float = 2.4):
    """The side faces of two boxes (0.3 px corner noise), each base corner of B fitted ``along_px``
    up its true epipolar line and ``off_px`` off it (alternating sides), as outline fits of blurred or
    noisy contacts put them: within the 3 px tolerance of the cameras' epipole, but with parallax
    lines that point anywhere."""
    from detectors.faces import Face

    scene = make_scene("two_boxes", seed=seed, size=(640, 480))
    H = _ground_homography(scene)
    e = np.append(scene.cameras[1].project(scene.cameras[0].centre[None])[0], 1.0)
    e /= np.linalg.norm(e)
    rng = np.random.default_rng(seed)
    pairings = []
    for k, box in enumerate(scene.objects):
        va, vb = (c.project(box.vertices) + rng.normal(0, 0.3, (8, 2)) for c in scene.cameras)
        for i in range(4):
            h = transfer(H, va[i:i + 1])[0]
            line = np.cross(np.append(h, 1.0), e)
            n = line[:2] / np.linalg.norm(line[:2])
            up = np.array([-n[1], n[0]]) * np.sign(np.array([-n[1], n[0]]) @ (vb[i + 4] - vb[i]))
            vb[i] = h + along_px * up + off_px * (-1) ** i * n
        fa, fb = [], []
        for j, f in enumerate(box.faces[2:]):  # the sides seen by both cameras
            X = box.vertices[list(f)]
            normal = np.cross(X[1] - X[0], X[2] - X[0])
            normal *= np.sign(normal @ (X.mean(axis=0) - box.vertices.mean(axis=0)))
            if all(normal @ (c.centre - X[0]) > 0 for c in scene.cameras):
                colour = np.array([40.0 * j + 150 * k, 120, 130])
                fa.append(Face(va[list(f)], colour))
                fb.append(Face(vb[list(f)], colour))
        pairings += face_pairings(fa, fb, H, face_offset=pairings[-1].face + 1 if pairings else 0, group=k)
    centre = np.mean([scene.cameras[1].project(o.vertices).mean(axis=0) for o in scene.objects], axis=0)
    return H, pairings, e, centre


def test_hypotheses_weight_corners_by_parallax():
    """A base corner a few px off the plane has a parallax line in any direction; in an unweighted
    meet it tilts the epipole as much as a top corner does, the top corners then miss by more than
    3 px and no hypothesis near the true epipole has support (multi_objects with noise of sd 8
    failed so). Weighted by parallax, as the refit is, the meets find it: unweighted, none of these
    20 scenes came within 2 degrees of it, nor reached the support the cameras' epipole has."""
    from detectors.faces import _Corners

    near, full = 0, 0
    for seed in range(20):
        H, pairings, e_true, centre = _two_boxes_with_lifted_base_corners(seed)
        truth_support = _Corners(H, pairings).support(e_true[None], FaceOptions().tol_px)[0]
        fit = epipole_from_faces(H, pairings, centre)
        if isinstance(fit, Failed):
            continue
        near += _angle(fit.e_b, e_true, centre) < 2.0
        full += fit.support >= truth_support
    assert near >= 12 and full >= 8  # 14 and 10 of 20


def test_faces_are_found_on_the_masks_window_as_on_the_whole_image(box_pair):
    """face_polygons works on the crop about the mask (FACE_WINDOW_PX beyond it); its faces are
    those of the same steps on the whole image, with the object far from the border or against it."""
    from detectors.corners import fit_polygon
    from detectors.faces import _face_regions, without_flat_vertices

    _, img_a, mask_a, *_ = box_pair
    options = FaceOptions()
    ys, xs = np.nonzero(mask_a)
    for dx, dy in ((0, 0), (-int(xs.min()), -int(ys.min()))):  # in place, and against the top-left border
        image, mask = np.roll(img_a, (dy, dx), axis=(0, 1)), np.roll(mask_a, (dy, dx), axis=(0, 1))
        whole = [(without_flat_vertices(fit_polygon(r, options.polygon_tol_px, max_vertices=12).vertices,
                                        options.polygon_tol_px), c) for r, c in _face_regions(image, mask, options)]
        found = face_polygons(image, mask, options)
        assert len(found) == len(whole) == 3
        for f, (polygon, colour) in zip(found, whole):
            assert np.array_equal(f.polygon, polygon) and np.array_equal(f.colour, colour)


def test_epipolar_residuals_by_matrix_products_equal_the_cross_products(box_pair):
    from detectors.faces import _Corners

    scene, img_a, mask_a, _, img_b, mask_b, _, H, e_b = box_pair
    pairings = face_pairings(face_polygons(img_a, mask_a), face_polygons(img_b, mask_b), H)
    corners = _Corners(H, pairings)
    E = np.random.default_rng(1).normal(size=(50, 3))
    L = np.cross(corners.hxa[None], E[:, None])
    want = np.abs((L * corners.xb[None]).sum(axis=2)) / np.linalg.norm(L[..., :2], axis=2)
    assert np.allclose(corners.residuals(E), want, rtol=1e-9, atol=1e-9)
