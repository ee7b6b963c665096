"""Keypoint backends and matching against a physically induced plane homography."""

from __future__ import annotations

import det_synth as syn
import numpy as np
import pytest

from detectors.features import FeatureOptions, MatchOptions, descriptor_distances, match_keypoints
from detectors.registry import DEFAULT_BACKEND, FEATURE_BACKENDS, get_backend
from detectors.types import Keypoints
from shadow.homography import transfer_error

# (backend, image size, min inlier ratio, max median error px, min matches). Sizes are small
# for the slow backends (kornia and scikit-image SIFT run on CPU).
CASES = [
    ("opencv_sift", (320, 240), 0.85, 0.6, 100),
    ("opencv_orb", (320, 240), 0.65, 1.2, 30),
    ("skimage_orb", (160, 120), 0.7, 1.2, 15),
    ("skimage_sift", (160, 120), 0.85, 0.6, 60),
    ("kornia_dog", (160, 120), 0.85, 0.6, 40),
    ("kornia_harris", (160, 120), 0.7, 1.2, 5),
]


def test_every_backend_is_tested_and_registered():
    assert {c[0] for c in CASES} == set(FEATURE_BACKENDS)
    assert DEFAULT_BACKEND == "opencv_sift"
    for name, backend in FEATURE_BACKENDS.items():
        assert backend.name == name


def test_unknown_backend_lists_valid_names():
    with pytest.raises(ValueError, match="opencv_sift"):
        get_backend("superpoint")


@pytest.mark.parametrize("name,size,min_ratio,max_median,min_matches", CASES)
def test_matches_obey_the_plane_homography(name, size, min_ratio, max_median, min_matches):
    a, b, H_ab = syn.warped_pair(size, seed=3)
    backend = get_backend(name)
    options = FeatureOptions(max_keypoints=800)
    kp_a, kp_b = backend.detect(a, options), backend.detect(b, options)
    matches = match_keypoints(kp_a, kp_b)
    err = transfer_error(H_ab, matches.xy_a, matches.xy_b)
    assert len(matches) >= min_matches
    assert np.mean(err < 2.0) >= min_ratio
    assert np.median(err) <= max_median
    assert np.array_equal(matches.xy_a, kp_a.xy[matches.idx_a])
    assert np.array_equal(matches.xy_b, kp_b.xy[matches.idx_b])


@pytest.mark.parametrize("name", ["opencv_sift", "opencv_orb", "skimage_orb"])
def test_keypoints_only_inside_the_mask(name):
    a, _, _ = syn.warped_pair((160, 120), seed=4)
    mask = np.zeros(a.shape, bool)
    mask[20:80, 30:110] = True
    kp = get_backend(name).detect(a, FeatureOptions(max_keypoints=300), mask=mask)
    assert len(kp) > 5
    ij = np.rint(kp.xy).astype(int)
    # OpenCV's own masking keeps keypoints whose rounded centre is on the mask.
    assert mask[ij[:, 1], ij[:, 0]].all()


def test_mask_of_the_wrong_shape_is_rejected():
    a, _, _ = syn.warped_pair((160, 120))
    with pytest.raises(ValueError, match="mask shape"):
        get_backend("opencv_sift").detect(a, mask=np.ones((10, 10), bool))


def test_low_texture_floor_needs_low_threshold_and_clahe():
    """A faint texture (contrast x0.08) yields few SIFT matches at OpenCV's default contrast 0.04;
    the floor settings recover it."""
    a, b, H_ab = syn.warped_pair((320, 240), seed=5, contrast=0.08)
    sift = get_backend("opencv_sift")

    def good(options: FeatureOptions) -> int:
        m = match_keypoints(sift.detect(a, options), sift.detect(b, options))
        return int(np.count_nonzero(transfer_error(H_ab, m.xy_a, m.xy_b) < 2.0)) if len(m) else 0

    opencv_default = good(FeatureOptions(contrast_threshold=0.04))  # OpenCV's SIFT default
    floor = good(FeatureOptions(contrast_threshold=0.005, clahe=True))
    assert floor >= 3 * max(opencv_default, 10)


def test_blank_image_gives_no_keypoints_and_no_matches():
    blank = np.full((120, 160), 90, np.uint8)
    for name in ("opencv_sift", "opencv_orb", "skimage_orb"):
        kp = get_backend(name).detect(blank)
        assert len(kp) == 0
        assert len(match_keypoints(kp, kp)) == 0


def _keypoints(desc: np.ndarray) -> Keypoints:
    n = len(desc)
    return Keypoints(np.arange(2 * n, dtype=float).reshape(n, 2), desc, np.ones(n), np.ones(n))


@pytest.mark.parametrize("method", ["ratio", "mutual", "ratio_mutual"])
def test_matching_recovers_a_permutation_of_noisy_descriptors(method, rng):
    desc_a = rng.standard_normal((200, 64)).astype(np.float32)
    perm = rng.permutation(200)
    desc_b = desc_a[perm] + 0.05 * rng.standard_normal((200, 64)).astype(np.float32)
    m = match_keypoints(_keypoints(desc_a), _keypoints(desc_b), MatchOptions(method=method))
    assert len(m) == 200
    assert np.array_equal(perm[m.idx_b], m.idx_a)


def test_ratio_test_rejects_ambiguous_matches(rng):
    desc_b = rng.standard_normal((50, 32)).astype(np.float32)
    twin = np.concatenate([desc_b, desc_b[:10] + 1e-3])       # 10 of A's targets are duplicated
    desc_a = desc_b[:20] + 0.01
    m = match_keypoints(_keypoints(desc_a), _keypoints(twin), MatchOptions(method="ratio"))
    assert set(m.idx_a) == set(range(10, 20))


def test_hamming_distance_of_binary_descriptors(rng):
    a = rng.integers(0, 256, (30, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (40, 32), dtype=np.uint8)
    expected = np.array([[np.unpackbits(x ^ y).sum() for y in b] for x in a])
    assert np.array_equal(descriptor_distances(a, b), expected)


@pytest.mark.parametrize("bad", [dict(max_keypoints=0), dict(contrast_threshold=0.0), dict(clahe_clip=-1.0),
                                 dict(clahe_tiles=0)])
def test_bad_feature_options_raise(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        FeatureOptions(**bad)


def test_bad_match_method_lists_choices():
    with pytest.raises(ValueError, match="ratio_mutual"):
        MatchOptions(method="lightglue")


def _reference_matches(desc_a, desc_b, options):
    """The matcher as first written: full distances, argmin both ways, partition for d2."""
    dist = descriptor_distances(desc_a, desc_b)
    rows = np.arange(len(desc_a))
    nn = np.argmin(dist, axis=1)
    d1, d2 = dist[rows, nn], np.partition(dist, 1, axis=1)[:, 1]
    ratio = np.where(d2 > 0, d1 / np.where(d2 > 0, d2, 1.0), 1.0)
    keep = np.ones(len(desc_a), bool)
    if options.method in ("ratio", "ratio_mutual"):
        keep &= ratio <= options.ratio
    if options.method in ("mutual", "ratio_mutual"):
        keep &= np.argmin(dist, axis=0)[nn] == rows
    return rows[keep], nn[keep], 1.0 - ratio[keep]


@pytest.mark.parametrize("method", ["ratio", "mutual", "ratio_mutual"])
def test_matching_on_squared_distances_equals_the_plain_matcher_even_with_tied_keypoints(method, rng):
    desc_b = rng.standard_normal((300, 128)).astype(np.float32)
    desc_a = desc_b[rng.permutation(300)[:250]] + 0.3 * rng.standard_normal((250, 128)).astype(np.float32)
    desc_a[100:110] = desc_a[:10]  # ten keypoints of A have exact twins: the first of each pair is kept
    options = MatchOptions(method=method)
    m = match_keypoints(_keypoints(desc_a), _keypoints(desc_b), options)
    ia, ib, score = _reference_matches(desc_a, desc_b, options)
    assert np.array_equal(m.idx_a, ia) and np.array_equal(m.idx_b, ib)
    assert np.allclose(m.score, score, atol=1e-6)
    if method != "ratio":
        assert len(np.unique(m.idx_b)) == len(m.idx_b)


@pytest.mark.parametrize("method", ["mutual", "ratio_mutual"])
def test_binary_matching_with_tied_hamming_distances_equals_the_plain_matcher(method, rng):
    """Hamming distances are integers and tie often: a keypoint of A is mutual only if it is the
    first of A's keypoints at its match's minimum, tied rows whose own nearest is elsewhere included."""
    for _ in range(20):
        desc_a = rng.integers(0, 256, (100, 2), dtype=np.uint8)  # 16-bit descriptors: distances 0-16, many ties
        desc_b = rng.integers(0, 256, (120, 2), dtype=np.uint8)
        options = MatchOptions(method=method)
        m = match_keypoints(_keypoints(desc_a), _keypoints(desc_b), options)
        ia, ib, _ = _reference_matches(desc_a, desc_b, options)
        assert np.array_equal(m.idx_a, ia) and np.array_equal(m.idx_b, ib)


def test_the_first_of_tied_rows_is_a_columns_nearest_even_when_its_own_nearest_is_elsewhere():
    from detectors.features import _mutual

    cost = np.array([[10.0, 5.0], [10.0, 20.0]], np.float32)  # rows 0 and 1 tie for column 0
    assert _mutual(cost, np.array([1, 0]), np.array([5.0, 10.0], np.float32)).tolist() == [True, False]


@pytest.mark.parametrize("binary", [False, True])
def test_matching_in_row_blocks_equals_the_plain_matcher_with_ties_across_blocks(binary, rng):
    """The cost matrix is built and reduced in blocks of 256 rows, split over two threads; the
    column minima and their ties are combined across blocks (rows 0-9 and 1190-1199 are twins
    here, five blocks apart)."""
    if binary:
        desc_b = rng.integers(0, 256, (900, 2), dtype=np.uint8)
        desc_a = rng.integers(0, 256, (1200, 2), dtype=np.uint8)
    else:
        desc_b = rng.standard_normal((900, 32)).astype(np.float32)
        desc_a = desc_b[rng.integers(0, 900, 1200)] + 0.3 * rng.standard_normal((1200, 32)).astype(np.float32)
    desc_a[1190:] = desc_a[:10]
    for method in ("ratio", "mutual", "ratio_mutual"):
        options = MatchOptions(method=method)
        m = match_keypoints(_keypoints(desc_a), _keypoints(desc_b), options)
        ia, ib, score = _reference_matches(desc_a, desc_b, options)
        assert np.array_equal(m.idx_a, ia) and np.array_equal(m.idx_b, ib)
        assert np.allclose(m.score, score, atol=1e-6)


@pytest.mark.parametrize("na,nb", [(257, 1), (257, 2), (513, 5), (300, 400), (1, 300)])
def test_blocked_costs_match_the_whole_product_and_keep_one_twin(na, nb, rng):
    """Every row is computed once, in order; the blocked costs agree with one whole product
    to float32 rounding (not bit for bit: the BLAS kernel's rounding depends on a row's
    place in its tile); and of two equal descriptors in different blocks the mutual check
    keeps at most one for the same column, whichever the kernel's rounding favours."""
    from detectors.features import _Costs, _row_blocks, descriptor_distances

    desc_b = rng.standard_normal((nb, 16)).astype(np.float32)
    desc_b /= np.linalg.norm(desc_b, axis=1, keepdims=True)  # unit rows, as RootSIFT's
    desc_a = rng.standard_normal((na, 16)).astype(np.float32)
    desc_a /= np.linalg.norm(desc_a, axis=1, keepdims=True)
    desc_a[-1] = desc_a[0]
    rows = np.concatenate([np.arange(r.start, r.stop)[new:] for r, new in _row_blocks(na)])
    assert np.array_equal(rows, np.arange(na))  # every row once, in order
    costs = _Costs(desc_a, desc_b)
    full = costs.columns(np.arange(nb))
    whole = descriptor_distances(desc_a, desc_b) ** 2
    assert np.allclose(full, whole, atol=1e-5)
    near = costs.nearest()
    assert np.allclose(near.low, full.min(axis=0), atol=1e-6)
    assert np.array_equal(near.nn, np.argmin(full, axis=1)) or np.allclose(
        full[np.arange(na), near.nn], full.min(axis=1), atol=1e-6)
    m = match_keypoints(_keypoints(desc_a), _keypoints(desc_b), MatchOptions(method="mutual"))
    kept = dict(zip(m.idx_a.tolist(), m.idx_b.tolist()))
    if na > 1 and 0 in kept and na - 1 in kept:
        assert kept[0] != kept[na - 1]  # two twins are never both a column's nearest
    assert len(set(m.idx_b.tolist())) == len(m.idx_b)  # mutual: one row per column
