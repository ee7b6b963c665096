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
