"""Object silhouettes from plane consistency, their pairing, and epipolar tangents."""

import cv2
import numpy as np
import pytest

from detectors.regions import RegionOptions, dilated, exposure_gains, object_masks, plane_evidence, warp_into, with_gains
from detectors.silhouettes import common_tangents, pair_objects, transfer
from pipeline.scenes import load_scene


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def box_masks():
    sc = load_scene("box_markers")
    a, b = (np.ascontiguousarray(im[..., ::-1]) for im in sc.load_images())
    H = sc.planes[0].homography_ab
    return sc, a, b, H, object_masks(a, b, [H])


def test_object_masks_match_the_rendered_truth(box_masks):
    sc, _, _, _, (la, lb, _, _) = box_masks
    assert la.max() == 1 and lb.max() == 1
    assert _iou(la > 0, sc.truth.object_id_a >= 0) > 0.9
    assert _iou(lb > 0, sc.truth.object_id_b >= 0) > 0.9


def test_plane_pixels_are_confirmed_and_objects_are_not(box_masks):
    sc, _, _, _, (_, _, ev_a, _) = box_masks
    on_object = sc.truth.object_id_a >= 0
    # object pixels near the contact have no parallax, so a few percent agree with the plane
    assert ev_a.confirmed[on_object].mean() < 0.05
    assert ev_a.confirmed[~on_object].mean() > 0.5


def test_pairing_under_the_plane_homography(box_masks):
    _, _, _, H, (la, lb, _, _) = box_masks
    assert pair_objects(la, lb, H) == [(1, 1)]
    assert pair_objects(la, np.zeros_like(lb), H) == []


def test_identical_views_leave_nothing_unexplained():
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (0, 0), 1.0)
    ev = plane_evidence(img, img, [np.eye(3)])
    assert not ev.unexplained.any()
    la, lb, _, _ = object_masks(img, img, [np.eye(3)])
    assert la.max() == 0 and lb.max() == 0


def test_warp_into_samples_b_at_h_x():
    img = np.arange(100, dtype=np.float32).reshape(10, 10)
    H = np.array([[1.0, 0, 2], [0, 1, 1], [0, 0, 1]])
    warped, valid = warp_into(img, H, (10, 10))
    assert warped[3, 4] == pytest.approx(img[4, 6])
    assert valid[0, 0] and not valid[9, 9]


def test_common_tangents_of_two_squares():
    P = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    Q = P + [30, 0]
    lines = common_tangents(P, Q)
    ys = sorted(-L[2] / L[1] for L in lines)   # both horizontal: y = 0 and y = 10
    assert np.allclose(ys, [0, 10], atol=1e-9)
    assert np.allclose(np.abs(lines[:, 0]), 0, atol=1e-9)


def test_nested_polygons_have_no_common_tangent():
    P = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    assert not common_tangents(P, 0.5 * P + 2.5)


def test_transfer_is_the_homography():
    H = np.array([[2.0, 0, 1], [0, 1, 0], [0, 0, 1]])
    assert np.allclose(transfer(H, [[1, 2]]), [[3, 2]])


def test_region_options_are_validated():
    with pytest.raises(ValueError, match="plane_diff"):
        RegionOptions(plane_diff=100.0)


def test_object_masks_do_not_depend_on_opencv_global_rng(box_masks):
    """grabCut's k-means draws from OpenCV's global RNG: a run must not depend on what ran before."""
    sc, a, b, H, (la, lb, _, _) = box_masks
    cv2.setRNGSeed(12345)
    cv2.randu(np.zeros((100, 100), np.float32), 0, 1)  # move the global state on
    la2, lb2, _, _ = object_masks(a, b, [H])
    assert np.array_equal(la, la2) and np.array_equal(lb, lb2)


def test_half_resolution_cut_keeps_the_outline(box_masks):
    """grabcut_scale 0.5: the cut at half size, then the outline recut at full size in a band."""
    sc, a, b, H, (la, lb, _, _) = box_masks
    ha, hb, _, _ = object_masks(a, b, [H], RegionOptions(grabcut_scale=0.5))
    assert _iou(ha > 0, sc.truth.object_id_a >= 0) > 0.9 and _iou(hb > 0, sc.truth.object_id_b >= 0) > 0.9
    assert _iou(ha > 0, la > 0) > 0.97
    with pytest.raises(ValueError, match="grabcut_scale"):
        RegionOptions(grabcut_scale=0.0)


def test_windowed_cut_agrees_with_a_whole_image_cut(box_masks):
    """Colour models learned at half size over the whole image, one frozen-model cut in the
    objects' window: close to grabCut over the whole full-size image."""
    from detectors.regions import _grabcut, _seeded_grabcut

    sc, a, b, H, _ = box_masks
    truth = sc.truth.object_id_a >= 0
    sure_fg = cv2.erode(truth.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0
    sure_bg = ~(cv2.dilate(truth.astype(np.uint8), np.ones((31, 31), np.uint8)) > 0)
    sure_bg[: sure_bg.shape[0] // 2] = False  # leave the upper half undecided, as real evidence does
    windowed = _grabcut(a, sure_fg, sure_bg, 5, 40)
    mask = np.full(truth.shape, cv2.GC_PR_BGD, np.uint8)
    near = cv2.dilate(sure_fg.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (81, 81))) > 0
    mask[near], mask[sure_bg], mask[sure_fg] = cv2.GC_PR_FGD, cv2.GC_BGD, cv2.GC_FGD
    _seeded_grabcut(a, mask, 5)
    whole = ((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)) & ~sure_bg
    assert _iou(windowed, whole) > 0.97
    assert _iou(windowed, truth) > 0.9
    # nothing beyond the window (40 px past the undecided band) joins an object
    far = ~(cv2.dilate(near.astype(np.uint8), np.ones((81, 81), np.uint8)) > 0)
    assert not (windowed & far).any()
    with pytest.raises(ValueError, match="grabcut_model_scale"):
        RegionOptions(grabcut_model_scale=1.5)


def _lowest_row(mask):
    return int(np.nonzero(mask.any(axis=1))[0].max())


@pytest.mark.parametrize("name", ["box_markers", "no_markers"])
def test_recut_outline_brings_the_foot_down_to_the_contact(name):
    """The graph cut's masks stop 4-9 px above the contact (the warp cannot tell an object's
    foot from its plane); recut by colour in a 4 px band (the run's default), each foot
    comes down by at least 3 px or to within 1 px of the rendered truth's, and the mask
    matches the truth better."""
    from detectors.regions import recut_outline
    from detectors.silhouettes import fill_convex

    sc = load_scene(name)
    a, b = (np.ascontiguousarray(im[..., ::-1]) for im in sc.load_images())
    la, lb, _, _ = object_masks(a, b, [sc.planes[0].homography_ab])
    for image, labels, truth_id in ((a, la, sc.truth.object_id_a), (b, lb, sc.truth.object_id_b)):
        for k in range(1, labels.max() + 1):
            mask = fill_convex(labels == k)
            before = mask.copy()
            truth = fill_convex(np.isin(truth_id, np.unique(truth_id[mask & (truth_id >= 0)])))
            recut = recut_outline(image, mask, 4)
            assert np.array_equal(mask, before)  # the input is left alone
            gap, recut_gap = _lowest_row(truth) - _lowest_row(mask), _lowest_row(truth) - _lowest_row(recut)
            assert gap >= 4  # the cut's foot is short ...
            assert recut_gap >= -1 and (recut_gap <= 1 or recut_gap <= gap - 3)  # ... the recut's much less
            assert _iou(fill_convex(recut), truth) > max(_iou(mask, truth), 0.97)


def test_recut_outline_moves_the_outline_by_at_most_the_band():
    from detectors.regions import recut_outline

    rng = np.random.default_rng(1)
    floor = cv2.GaussianBlur(rng.integers(60, 200, (120, 160), dtype=np.uint8), (0, 0), 1.0)
    image = np.dstack([floor] * 3)
    image[30:90, 50:110] = (40, 40, 200)  # a red square
    short = np.zeros((120, 160), bool)
    short[30:80, 50:110] = True  # its mask, 10 px short of its foot
    assert _lowest_row(recut_outline(image, short, 4)) == 83  # the band's edge: no further
    assert _lowest_row(recut_outline(image, short, 12)) == 89  # the whole foot
    assert np.array_equal(recut_outline(image, short, 0), short)
    assert not recut_outline(image, np.zeros_like(short), 4).any()
    gray = recut_outline(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), short, 12)
    assert _lowest_row(gray) == 89


def test_dilated_equals_a_whole_image_dilation():
    rng = np.random.default_rng(5)
    for _ in range(40):
        mask = np.zeros((int(rng.integers(5, 90)), int(rng.integers(5, 90))), bool)
        for _ in range(int(rng.integers(0, 4))):
            y, x = rng.integers(0, mask.shape[0]), rng.integers(0, mask.shape[1])
            mask[y:y + int(rng.integers(1, 15)), x:x + int(rng.integers(1, 15))] = True
        r = int(rng.integers(1, 25))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        assert np.array_equal(dilated(mask, r), cv2.dilate(mask.astype(np.uint8), kernel) > 0)


def test_appearance_cells_and_channel_maxima_are_the_plain_formulas():
    """The lookup-table cells and the channel maxima equal the int64 / numpy formulas they replace."""
    from detectors.regions import _appearance_index, _channel_max, _gray, _window_stats

    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 256, (60, 80, 3)).astype(np.uint8), (0, 0), 1.0)
    lab = cv2.cvtColor(cv2.GaussianBlur(img, (0, 0), 1.0), cv2.COLOR_BGR2LAB).astype(np.int64)
    q = lab * 12 // 256
    tex = np.digitize(np.sqrt(_window_stats(_gray(img), 2)[1]), [2.0, 5.0, 10.0])
    assert np.array_equal(_appearance_index(img), ((q[..., 0] * 12 + q[..., 1]) * 12 + q[..., 2]) * 4 + tex)
    for bins in (25, 26, 40):  # 26 and more need more than uint16's cells
        q = lab * bins // 256
        assert np.array_equal(_appearance_index(img, bins), ((q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]) * 4 + tex)
    values = rng.normal(size=(60, 80, 3)).astype(np.float32)
    assert np.array_equal(_channel_max(values), values.max(axis=2))
    grey = values[..., 0]
    assert _channel_max(grey) is grey  # one channel: nothing to take the maximum of


def _gained(image, gains):
    return np.clip(image.astype(np.float64) * np.asarray(gains), 0, 255).round().astype(np.uint8)


def test_exposure_gains_recover_each_channels_gain_under_the_plane(box_masks):
    """box_markers (gains exactly 1: many blurred pixels agree to the bit), then B exposed
    brighter or darker and white-balanced warmer: the gains that take B back to A, to 1 %,
    though the box is displaced by its parallax; a copy of B with them applied gives gains 1."""
    sc, a, b, H, _ = box_masks
    assert np.array_equal(exposure_gains(a, b, H), np.ones(3))
    for gains in ([1.2, 1.2, 1.2], [0.85, 0.85, 0.85], [0.9, 1.0, 1.12]):
        got = exposure_gains(a, _gained(b, gains), H)
        assert np.allclose(got, 1.0 / np.asarray(gains), rtol=0.01), (gains, got)
        assert np.allclose(exposure_gains(a, with_gains(_gained(b, gains), got), H), 1.0, atol=0.01)


def test_exposure_gains_need_usable_pixels_and_take_gray_images():
    """Black and saturated pixels say nothing about the exposure: too few others give gains of 1.
    A gray pair gives one gain."""
    dark = np.full((60, 80, 3), 5, np.uint8)
    assert np.array_equal(exposure_gains(dark, dark // 2, np.eye(3)), np.ones(3))
    rng = np.random.default_rng(1)
    gray = cv2.GaussianBlur(rng.integers(40, 200, (120, 160), dtype=np.uint8), (0, 0), 2.0)
    got = exposure_gains(gray, _gained(gray, 0.8), np.eye(3))
    assert got.shape == (1,) and got[0] == pytest.approx(1.25, rel=0.01)
    assert np.array_equal(with_gains(gray, np.array([1.0])), gray)
    assert with_gains(gray, np.array([2.0])).max() == 255


def test_exposure_gains_take_views_of_other_sizes_and_refuse_mismatched_channels(box_masks):
    """B at 0.75 of A's size (the pipeline allows it): the homography carries the scaling and the
    gains are B's own. Channels that differ, or a gain per channel missing, are errors."""
    sc, a, b, H, _ = box_masks
    small = cv2.resize(_gained(b, [1.25, 1.25, 1.25]), None, fx=0.75, fy=0.75, interpolation=cv2.INTER_AREA)
    S = np.array([[0.75, 0, 0.5 * 0.75 - 0.5], [0, 0.75, 0.5 * 0.75 - 0.5], [0, 0, 1.0]])
    assert np.allclose(exposure_gains(a, small, S @ H), 0.8, rtol=0.01)
    with pytest.raises(ValueError, match="channels"):
        exposure_gains(a, cv2.cvtColor(b, cv2.COLOR_BGR2GRAY), H)
    with pytest.raises(ValueError, match="one gain per channel"):
        with_gains(b, np.array([1.1]))
    with pytest.raises(ValueError, match="uint8"):
        with_gains(b.astype(np.uint16), np.ones(3))


def test_fill_convex_is_the_hull_of_every_pixel():
    """The hull from the outer contours is the hull of all the mask's pixels, filled the same:
    on scattered pixels, blobs with holes, single pixels and lines."""
    import cv2

    from detectors.silhouettes import fill_convex

    def of_every_pixel(mask):
        out = np.zeros(mask.shape, np.uint8)
        cv2.fillPoly(out, [cv2.convexHull(np.argwhere(mask)[:, ::-1].astype(np.int32))], 1)
        return out > 0

    rng = np.random.default_rng(0)
    masks = [rng.random((int(h), int(w))) < p for h, w, p in zip(rng.integers(5, 120, 60), rng.integers(5, 120, 60),
                                                                  rng.uniform(0.001, 0.3, 60))]
    masks += [cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0 for m in masks[:20]]
    single, line = np.zeros((9, 9), bool), np.zeros((9, 9), bool)
    single[4, 4], line[2, 1:8] = True, True
    for mask in [m for m in masks if m.any()] + [single, line]:
        np.testing.assert_array_equal(fill_convex(mask), of_every_pixel(mask))
    assert not fill_convex(np.zeros((5, 5), bool)).any()
