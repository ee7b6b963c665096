"""The real photo pairs of data/real: their files, origin notes, and the Playtable truth's geometry."""
import json

import cv2
import numpy as np
import pytest

from pipeline.evaluate import score_homography
from pipeline.scenes import REAL_DIR, list_real_pairs, load_real_pair
from tests.conftest import script_module

PAIRS = ("middlebury2014_playtable", "middlebury2014_playtable_q", "tum_fr3_desk_cube")


@pytest.fixture(scope="module")
def playtable_q():
    return load_real_pair("middlebury2014_playtable_q")


def test_the_real_pairs_are_listed_with_their_origin_and_licence_notes():
    assert set(PAIRS) <= set(list_real_pairs())
    for name in PAIRS:
        sc = load_real_pair(name)
        notes = "\n".join(sc.meta["notes"].values())
        assert "Licence" in notes and ("github.com" in notes or "Source repository" in notes), name
        a, b = sc.load_images()
        assert a.shape == b.shape == (sc.height, sc.width, 3) and a.dtype == np.uint8
    assert "Scharstein" in "".join(load_real_pair("middlebury2014_playtable").meta["notes"].values())
    assert "CC BY 4.0" in "".join(load_real_pair("tum_fr3_desk_cube").meta["notes"].values())


def test_pairs_without_truth_have_only_images():
    sc = load_real_pair("tum_fr3_desk_cube")
    assert sc.planes == () and sc.cameras == {} and sc.truth.vis_a is None and sc.height_ratio is None
    assert (sc.width, sc.height) == (640, 480)


def test_an_unknown_pair_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown real pair 'nope'.*tum_fr3_desk_cube"):
        load_real_pair("nope")
    assert load_real_pair(REAL_DIR / "tum_fr3_desk_cube").name == "tum_fr3_desk_cube"   # by path too


def test_playtable_truth_matches_its_readme(playtable_q):
    """README.txt: 112609 plane pixels in A (35.8 %), 98493 in B; 6.90 % / 1.02 % of them below 0.98."""
    t = playtable_q.truth
    plane_a, plane_b = t.plane_id_a == 0, t.plane_id_b == 0
    assert plane_a.sum() == 112609 and plane_b.sum() == 98493
    assert np.array_equal(np.isfinite(t.vis_a), plane_a) and np.array_equal(np.isfinite(t.vis_b), plane_b)
    assert abs((t.vis_a[plane_a] < 0.98).mean() - 0.0690) < 5e-4
    assert abs((t.vis_b[plane_b] < 0.98).mean() - 0.0102) < 5e-4
    # the floor is the lower part of the image
    assert plane_a[int(0.85 * playtable_q.height):].mean() > 0.8 and plane_a[: int(0.3 * playtable_q.height)].mean() < 0.01


def test_playtable_homography_is_the_cameras_and_plane_one(playtable_q):
    """H = K_b (R + t n^T / d') K_a^-1 for camera A = world (metres), and the heights from the plane."""
    ca, cb, pl = playtable_q.cameras["a"], playtable_q.cameras["b"], playtable_q.planes[0]
    assert np.allclose(ca.R, np.eye(3)) and np.allclose(ca.t, 0) and np.allclose(cb.centre, [0.193006, 0, 0])
    # a point X on the plane (n . X = d) maps as R X + t = (R + t n^T / d) X
    H = cb.K @ (cb.R + np.outer(cb.t, pl.normal) / pl.d) @ np.linalg.inv(ca.K)
    assert np.allclose(H / H[2, 2], pl.homography_ab, atol=1e-9)
    assert abs(pl.height_a - 1.2868) < 1e-4 and abs(playtable_q.height_ratio - pl.height_b / pl.height_a) < 1e-12


def test_playtable_floor_homography_aligns_the_photos(playtable_q):
    """Warping B through the floor homography onto A matches A's floor far better than no warp."""
    a, b = (im.astype(np.float32).mean(-1) for im in playtable_q.load_images())
    floor = playtable_q.truth.plane_id_a == 0
    # warped(x) = b(H x): WARP_INVERSE_MAP samples the source at M x
    warped = cv2.warpPerspective(b, playtable_q.planes[0].homography_ab, (a.shape[1], a.shape[0]),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    lit = floor & (playtable_q.truth.vis_a > 0.98)
    assert np.abs(warped - a)[lit].mean() < 0.4 * np.abs(b - a)[lit].mean()


def test_the_half_size_playtable_is_the_quarter_size_one_twice_as_large(playtable_q):
    """What bench/real_pairs.py relies on to score the half-size pair against the quarter-size truth."""
    half = load_real_pair("middlebury2014_playtable")
    assert (half.width, half.height) == (2 * playtable_q.width, 2 * playtable_q.height)
    for big, small in zip(half.load_images(), playtable_q.load_images()):
        mean = cv2.resize(big, (small.shape[1], small.shape[0]), interpolation=cv2.INTER_AREA).astype(float)
        assert np.abs(mean - small).mean() < 2.0


def test_real_pairs_bench_scores_a_perfect_half_size_run_as_perfect(playtable_q, tmp_path):
    """A run folder at twice the truth's size holding the truth itself (each pixel repeated 2 x 2,
    1 off the floor) and the floor homography in half-size pixels scores IoU 1 and 0 px."""
    bench = script_module("bench/real_pairs.py")
    for v in "ab":
        vis = np.nan_to_num(playtable_q.truth.get("vis", v), nan=1.0)
        np.save(tmp_path / f"visibility_{v}.npy", np.kron(vis, np.ones((2, 2))).astype(np.float32))
    S = np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1]])
    H_half = S @ playtable_q.planes[0].homography_ab @ np.linalg.inv(S)
    (tmp_path / "report.json").write_text(json.dumps({"planes": [{"id": "plane0", "homography_ab": H_half.tolist()}]}))
    scored = bench._scaled_scores(tmp_path, playtable_q, 2)
    assert scored["views"]["a"]["iou_shadow"] == 1.0 and scored["views"]["b"]["iou_shadow"] == 1.0
    assert scored["views"]["a"]["mae"] < 1e-6
    assert scored["planes"]["floor"]["found_as"] == "plane0" and scored["planes"]["floor"]["median"] < 1e-9
    assert score_homography(np.eye(3), playtable_q.planes[0].homography_ab, playtable_q.truth.plane_id_a == 0)["median"] > 5
