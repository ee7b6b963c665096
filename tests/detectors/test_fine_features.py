"""Fine-scale SIFT and the tight plane search on a real small photo pair with a disparity truth.

The quarter-size Middlebury Playtable (681 x 462): its carpet's texture is finer than SIFT's
default blur, and its floor, wall and shelves are seen by a rectified pair, whose planes'
homographies all have the form ``x_B = x_A - d(x, y)``: one homography bent over floor and
wall can take more matches within a px than the floor's own.
"""

import cv2
import numpy as np
import pytest

from detectors.options import FeatureOptions, MultiPlaneOptions
from detectors.registry import detect_and_match
from detectors.robust import fit_planes
from pipeline.evaluate import score_homography
from pipeline.scenes import load_real_pair

FINE = FeatureOptions(sigma=1.0, max_keypoints=8000)


@pytest.fixture(scope="module")
def playtable_q():
    sc = load_real_pair("middlebury2014_playtable_q")
    a, b = sc.load_images()
    floor = np.isfinite(sc.truth.get("vis", "a"))
    return a, b, floor, sc.plane("floor").homography_ab


def _on_floor(matches, floor: np.ndarray, H_true: np.ndarray, tol_px: float = 1.0) -> int:
    """Matches in A's truth floor whose B point is within ``tol_px`` of the floor's homography."""
    xa, xb = matches.xy_a, matches.xy_b
    p = cv2.perspectiveTransform(xa.reshape(-1, 1, 2), H_true).reshape(-1, 2)
    r, c = np.clip(np.rint(xa[:, 1]).astype(int), 0, floor.shape[0] - 1), np.clip(np.rint(xa[:, 0]).astype(int), 0,
                                                                                   floor.shape[1] - 1)
    return int((floor[r, c] & (np.hypot(*(p - xb).T) < tol_px)).sum())


def test_a_finer_sift_scale_finds_the_carpet(playtable_q):
    a, b, floor, H = playtable_q
    _, _, coarse = detect_and_match(a, b, "opencv_sift", FeatureOptions(max_keypoints=8000))
    _, _, fine = detect_and_match(a, b, "opencv_sift", FINE)
    # measured: 11 against 359 (BGR, as the run reads them)
    assert _on_floor(fine, floor, H) > 5 * max(_on_floor(coarse, floor, H), 1)
    assert _on_floor(fine, floor, H) >= 150


def test_the_tight_search_keeps_the_floor_and_not_a_bent_mixture(playtable_q):
    a, b, floor, H = playtable_q
    _, _, matches = detect_and_match(a, b, "opencv_sift", FINE)
    fits = fit_planes(matches, MultiPlaneOptions())
    errors = [score_homography(f.H_ab, H, floor)["median"] for f in fits]
    # the floor is found, to the truth's 0.1 px (the bent fit that MAGSAC's tight search
    # takes is 1.9 px off it); the largest consensus (2 px) is that mixture
    assert min(errors) < 0.5, errors
    best = fits[int(np.argmin(errors))]
    assert best.spread_px < 0.3


def test_the_sift_scale_is_an_option():
    with pytest.raises(ValueError, match="sigma"):
        FeatureOptions(sigma=0.0)
    with pytest.raises(ValueError, match="tight_method"):
        MultiPlaneOptions(tight_method="lmeds")


def test_the_plane_step_detects_again_finer_where_its_planes_explain_few_matches(playtable_q):
    from pipeline.config import resolve
    from pipeline.detection import Detection
    from pipeline.planes import MIN_PLANE_SHARE, find_planes

    a, b, floor, H = playtable_q
    det = Detection()
    planes, _ = find_planes(a[..., ::-1].copy(), b[..., ::-1].copy(), resolve("balanced"), det)  # BGR, as read
    fine = det.counts["fine_features"]
    assert fine["share"] < MIN_PLANE_SHARE < fine["fine_share"] and fine["kept"]
    assert any("finer scale" in w for w in det.warnings)
    assert min(score_homography(p.H_ab, H, floor)["median"] for p in planes) < 0.5


def test_planes_with_markers_keep_their_features():
    from pipeline.config import resolve
    from pipeline.detection import Detection
    from pipeline.planes import find_planes
    from pipeline.scenes import load_scene

    a, b = load_scene("hard").load_images()  # its marker plane explains 6 % of the matches
    det = Detection()
    find_planes(a[..., ::-1].copy(), b[..., ::-1].copy(), resolve("balanced"), det)
    assert "fine_features" not in det.counts


def test_no_plane_at_either_scale_says_so():
    """The white TUM desk: too few matches on a plane at either scale (11 and 12 of 30)."""
    from pipeline.config import resolve
    from pipeline.detection import AutoFailure, Detection
    from pipeline.planes import find_planes

    a, b = load_real_pair("tum_fr3_desk_cube").load_images()
    with pytest.raises(AutoFailure, match=r"no receiving plane: .*needs 30; at a finer scale \(SIFT sigma 1.0\), "
                                          r"\d+ matches: \d+ inliers of \d+ matches, needs 30"):
        find_planes(a[..., ::-1].copy(), b[..., ::-1].copy(), resolve("balanced"), Detection())
