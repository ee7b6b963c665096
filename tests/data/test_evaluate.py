"""score_visibility / score_homography on small hand-checkable inputs."""
import math

import numpy as np
import pytest

from pipeline.evaluate import score_homography, score_visibility

N = math.nan


def test_score_visibility_by_hand():
    truth = np.array([[1.0, 0.0, 0.4, N],
                      [1.0, 0.99, 0.97, N]])
    pred = np.array([[1.0, 0.2, 0.6, 0.0],    # the NaN-truth pixel is ignored
                     [0.5, 1.0, 1.0, 0.3]])
    s = score_visibility(pred, truth)
    # valid errors: 0, .2, .2, .5, .01, .03 -> mean 0.94 / 6
    assert s["n_valid"] == 6
    assert s["mae"] == pytest.approx(0.94 / 6)
    # shadow pixels (truth<.98 or pred<.98): (0,1) (0,2) (1,0) (1,2) -> .2 .2 .5 .03
    assert s["mae_shadow"] == pytest.approx(0.93 / 4)
    # umbra: pred<.5 {(0,1)}; truth<.5 {(0,1),(0,2)} -> 1/2
    assert s["iou_umbra"] == pytest.approx(0.5)
    # shadow: pred<.98 {(0,1),(0,2),(1,0)}; truth<.98 {(0,1),(0,2),(1,2)} -> 2/4
    assert s["iou_shadow"] == pytest.approx(0.5)
    assert s["n_shadow"] == 3


def test_score_visibility_empty_sets_and_perfect():
    truth = np.ones((3, 3))
    s = score_visibility(np.ones((3, 3)), truth)
    assert s["iou_umbra"] == 1.0 and s["iou_shadow"] == 1.0 and s["mae"] == 0.0
    assert math.isnan(s["mae_shadow"]) and s["n_shadow"] == 0
    s = score_visibility(np.full((3, 3), 0.2), truth)   # all predicted umbra, none true
    assert s["iou_umbra"] == 0.0 and s["mae"] == pytest.approx(0.8) and s["mae_shadow"] == pytest.approx(0.8)


def test_score_visibility_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        score_visibility(np.ones((2, 2)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        score_visibility(np.array([[N, 1.0]]), np.array([[1.0, 1.0]]))


def test_score_homography_by_hand():
    mask = np.zeros((4, 5), bool)
    mask[1, 2] = mask[3, 4] = True       # pixels (x=2, y=1) and (x=4, y=3)
    Ht = np.eye(3)
    Hp = np.array([[1.0, 0, 3.0], [0, 1.0, 4.0], [0, 0, 1.0]])   # shift by (3, 4): error 5 everywhere
    s = score_homography(Hp, Ht, mask)
    assert s == {"mean": pytest.approx(5.0), "median": pytest.approx(5.0), "max": pytest.approx(5.0), "n": 2}
    # a scaling about the origin: errors |x| at (2,1) and (4,3): sqrt(5), 5
    Hs = np.diag([2.0, 2.0, 1.0])
    s = score_homography(Hs, Ht, mask)
    assert s["max"] == pytest.approx(5.0) and s["mean"] == pytest.approx((math.sqrt(5) + 5) / 2)
    # projective scale of H does not matter
    assert score_homography(7 * Ht, Ht, mask)["max"] == pytest.approx(0.0)
    assert score_homography(Hp, Ht, np.zeros((4, 5), bool))["n"] == 0


def test_planes_named_by_the_run_are_matched_to_the_truth_planes_they_fit():
    """An automatic run names its planes after what found them ("markers 0,1", "plane1"): each
    truth plane is scored under the run's plane that fits it best, and an extra one is listed."""
    from pipeline.evaluate import _match_planes
    from pipeline.scenes import load_scene

    sc = load_scene("slab")
    shift = np.array([[1.0, 0, 0.5], [0, 1, 0], [0, 0, 1]])  # 0.5 px right in B
    pred = {"plane1": (shift @ sc.planes[1].homography_ab).tolist(), "markers 0": sc.planes[0].homography_ab.tolist(),
            "plane2": np.eye(3).tolist()}
    planes, extra = _match_planes(sc, pred)
    assert list(planes) == sc.plane_ids
    assert planes[sc.planes[0].id]["found_as"] == "markers 0" and planes[sc.planes[0].id]["median"] < 1e-9
    assert planes[sc.planes[1].id]["found_as"] == "plane1"
    assert planes[sc.planes[1].id]["median"] == pytest.approx(0.5, abs=1e-6)
    assert extra == ["plane2"]
    same_ids = {p.id: p.homography_ab.tolist() for p in sc.planes}
    planes, extra = _match_planes(sc, same_ids)
    assert not extra and all("found_as" not in s for s in planes.values())
    # a run that found only the top: the ground is missing, not scored on the top's plane
    planes, extra = _match_planes(sc, {"plane1": sc.planes[1].homography_ab.tolist()})
    assert planes[sc.planes[0].id] == {"missing": True} and planes[sc.planes[1].id]["found_as"] == "plane1"
    assert not extra
