"""The automatic run: input handling, failure reports, and the detection steps."""

import json

import cv2
import numpy as np
import pytest

from pipeline.cli import EXIT_DETECTION_FAILED, main
from pipeline.config import ConfigError, resolve
from pipeline.detection import check_pair, detection_image, to_original
from pipeline.evaluate import evaluate_run
from pipeline.points_io import InputError
from pipeline.scenes import load_scene


@pytest.fixture(scope="module")
def box():
    sc = load_scene("box_markers")
    return sc.image_a_path, sc.image_b_path


@pytest.mark.parametrize("kind", ["gray", "bgra", "16bit"])
def test_detection_image_is_8bit_bgr(kind):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    src = {"gray": cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), "bgra": cv2.cvtColor(img, cv2.COLOR_BGR2BGRA),
           "16bit": img.astype(np.uint16) * 257}[kind]
    out, scale = detection_image(src, 1600)
    assert out.dtype == np.uint8 and out.shape == (40, 50, 3) and scale == 1.0
    if kind == "16bit":
        assert np.array_equal(out, img)


def test_huge_images_are_downscaled_and_points_map_back():
    img = np.zeros((3000, 4000, 3), np.uint8)
    out, scale = detection_image(img, 1000)
    assert out.shape[:2] == (750, 1000) and scale == pytest.approx(0.25)
    # pixel centres: detection (x + 0.5) / s - 0.5
    assert np.allclose(to_original([[0.0, 0.0], [999.0, 749.0]], scale), [[1.5, 1.5], [3997.5, 2997.5]])


def test_blank_and_identical_pairs_are_rejected():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 255, (30, 30, 3), dtype=np.uint8)
    with pytest.raises(InputError, match="blank"):
        check_pair(np.full_like(img, 128), img)
    with pytest.raises(InputError, match="identical"):
        check_pair(img, img.copy())
    check_pair(img, img[::-1].copy())


@pytest.mark.parametrize("shape,dtype", [((40, 50, 3), np.uint8), ((40, 50), np.uint16), ((40, 50, 4), np.uint8),
                                         ((40, 50, 6), np.uint8), ((40, 50, 1), np.uint16)])
def test_the_blank_check_reads_numpys_mean_and_deviation(shape, dtype):
    from pipeline.detection import _mean_std

    img = np.random.default_rng(3).integers(0, np.iinfo(dtype).max, shape).astype(dtype)
    mean, std = _mean_std(img)
    assert mean == pytest.approx(img.mean(), rel=1e-12) and std == pytest.approx(img.std(), rel=1e-9)
    assert _mean_std(np.full(shape, 7, dtype)) == pytest.approx((7.0, 0.0), abs=1e-9)


def test_the_blank_check_keeps_numpys_verdict_at_its_threshold():
    """An image at the threshold: numpy's deviation is 1.0 (not blank), cv2.meanStdDev's rounds to
    0.9999999999999999; at the threshold numpy's own value decides."""
    from pipeline.detection import BLANK_STD, _mean_std

    img = np.array([103, 101, 100, 100, 101, 101, 100, 103, 100, 101, 101, 101], np.uint8).reshape(2, 2, 3)
    assert img.std() == BLANK_STD and _mean_std(img)[1] == img.std()
    for odd in (np.ones((4, 4), bool), np.full((4, 4), 1e9, np.float64) + np.arange(16).reshape(4, 4)):
        assert _mean_std(odd) == (float(odd.mean()), float(odd.std()))  # numpy decides where OpenCV cannot


@pytest.mark.parametrize("shape,dtype", [((30, 40, 3), np.uint8), ((30, 40), np.uint16), ((30, 40, 4), np.uint8)])
def test_composite_changes_the_shaded_pixels_only_and_as_darken_does(shape, dtype):
    from pipeline.imageio import to_dtype
    from pipeline.run import composite
    from shadow.composite import darken

    rng = np.random.default_rng(4)
    img = rng.integers(0, np.iinfo(dtype).max, shape).astype(dtype)
    vis = np.ones(shape[:2])
    vis[5:20, 10:30] = rng.uniform(-0.2, 1.3, (15, 20))  # outside [0, 1] too: darken clips
    before = img.copy()
    out = composite(img, vis, 0.6)
    assert out.dtype == img.dtype and np.array_equal(out, to_dtype(darken(img, vis, 0.6), img.dtype))
    assert np.array_equal(img, before)  # the input is left alone
    if img.ndim == 3 and img.shape[2] == 4:
        assert np.array_equal(out[..., 3], img[..., 3])
    with pytest.raises(ValueError, match="does not match"):
        composite(img, vis[:-1], 0.6)


def _one_line(err):
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "Traceback" not in err
    return lines[0]


def test_cli_blank_image_is_one_line_and_writes_nothing(tmp_path, box, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((48, 64, 3), 90, np.uint8))
    out = tmp_path / "out"
    assert main(["run", str(blank), str(box[1]), "--out", str(out)]) == 2
    assert "blank" in _one_line(capsys.readouterr().err)
    assert not out.exists()


def test_cli_same_image_twice(tmp_path, box, capsys):
    out = tmp_path / "out"
    assert main(["run", str(box[0]), str(box[0]), "--out", str(out)]) == 2
    assert "identical" in _one_line(capsys.readouterr().err)
    assert not out.exists()


def test_cli_automatic_run_on_the_bundled_box(tmp_path, box, capsys):
    """No points given: planes, object, faces, epipole and vertices are all found, and the
    shadow agrees with the rendered truth (measured 0.96 / 0.94 any-shadow IoU)."""
    out = tmp_path / "out"
    assert main(["run", str(box[0]), str(box[1]), "--out", str(out)]) == 0
    for name in ("visibility_a.npy", "shadowed_a.png", "overlay_a.png", "overlay_b.png", "points.json", "report.json"):
        assert (out / name).exists(), name
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "ok"
    assert report["detection"]["epipole"]["source"] == "object face corners"
    assert report["detection"]["exposure"] == {"gains_b_to_a": [1.0, 1.0, 1.0], "plane": "markers 0,1,2,3", "applied": False}
    result = evaluate_run(out, load_scene("box_markers"))
    for view in "ab":
        assert result["views"][view]["iou_shadow"] > 0.9, result["views"][view]


def _plane_only_pair():
    """A textured plane seen twice through a known homography, and nothing on it."""
    rng = np.random.default_rng(5)
    tex = cv2.resize(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
    H = np.array([[1.02, 0.03, -12.0], [-0.01, 0.98, 6.0], [2e-5, 1e-5, 1.0]])
    return tex, cv2.warpPerspective(tex, H, (640, 480), borderMode=cv2.BORDER_REFLECT)


def test_cli_failure_writes_the_diagnostics_only(tmp_path, capsys):
    """A plane with no object on it: exit 4, one line, and only the report, config and overlays."""
    a, b = _plane_only_pair()
    pa, pb, out = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "out"
    cv2.imwrite(str(pa), a)
    cv2.imwrite(str(pb), b)
    code = main(["run", str(pa), str(pb), "--out", str(out)])
    err = _one_line(capsys.readouterr().err)
    assert code == EXIT_DETECTION_FAILED
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and report["error"] in err and "no object" in err
    assert len(report["detection"]["planes"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "overlay_a.png", "overlay_b.png", "report.json"]


def test_unknown_preset_and_bad_detect_values(tmp_path, box, capsys):
    assert main(["run", str(box[0]), str(box[1]), "--out", str(tmp_path / "o"), "--preset", "turbo"]) == 2
    assert "unknown preset 'turbo'" in _one_line(capsys.readouterr().err)
    with pytest.raises(ConfigError, match="opencv_sift"):
        resolve(None, None, ["detect.feature_backend=superpoint"])


def test_bad_toml_is_one_line(tmp_path, box, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[detect\nfeatures = 1")
    assert main(["run", str(box[0]), str(box[1]), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    _one_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_presets_set_the_detector_budget():
    assert resolve("fast").detect.max_side < resolve("balanced").detect.max_side < resolve("accurate").detect.max_side


def test_the_accurate_preset_meets_slabs_targets(tmp_path):
    """`accurate` keeps balanced's 4000 keypoints: with 8000, on slab (640x480) the extra matches
    move its one-face epipole, and B falls to IoU 0.874, MAE 0.108. With 4000 it scores as balanced
    does (0.922 / 0.942, 0.047 / 0.039), since the images are below both presets' sizes."""
    from pipeline.api import run_and_save

    sc = load_scene("slab")
    run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve("accurate"))
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.9
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.05


def _blurred_pair(scene, sigma: float, folder) -> list:
    """The scene's two photos with Gaussian blur ``sigma`` px, written to ``folder``."""
    paths = []
    for name, src in zip("ab", (scene.image_a_path, scene.image_b_path)):
        p = folder / f"{name}.png"
        cv2.imwrite(str(p), cv2.GaussianBlur(cv2.imread(str(src)), (0, 0), sigma))
        paths.append(p)
    return paths


def test_blurred_pair_fails_clearly_instead_of_a_wrong_shadow(tmp_path, capsys):
    """Gaussian blur of 2 px: the cut takes blobs of floor with the cube, whose silhouette's tangents
    then miss even the cameras' epipole by 47 px. The face corners, their hypotheses weighted by
    parallax, find that epipole (0.3 degrees off; unweighted they agree on one 83 degrees off), but
    the silhouettes cannot confirm it, and the run stops (BENCHMARKS.md §7c). Exit 4, one line."""
    paths = _blurred_pair(load_scene("multi_objects"), 2.0, tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(paths[0]), str(paths[1]), "--out", str(out)]) == EXIT_DETECTION_FAILED
    err = _one_line(capsys.readouterr().err)
    assert "unreliable epipole" in err
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and not (out / "visibility_a.npy").exists()


def test_a_base_point_needs_its_plane_beside_it():
    from pipeline.objects import touches_plane

    mask = np.zeros((60, 60), bool)
    mask[10:40, 20:40] = True  # an object standing on plane 0 (below it), against plane 1 (above)
    labels = np.full((60, 60), -1, np.int8)
    labels[40:, :] = 0
    labels[:25, :] = 1
    points = np.array([[30.0, 40.0], [39.5, 12.0], [30.0, 25.0], [np.nan, np.nan]])
    # the foot touches plane 0; a top corner has plane 1 beside it; inside the mask there is
    # nothing outside it to judge by, and neither for a point that is not there
    np.testing.assert_array_equal(touches_plane(points, mask, labels, 0), [True, False, True, True])
    assert touches_plane(points, mask, labels, 1)[1]
    assert touches_plane(points, mask, None, 0).all()


def test_a_contact_corner_hidden_in_the_other_view_is_found():
    """A silhouette corner whose plane transfer falls deep inside the other view's silhouette,
    with its plane beside it, is a contact corner the object hides there."""
    from detectors.corners import outline_distance
    from pipeline.objects import hidden_contacts

    mask_a = np.zeros((100, 100), bool)
    mask_a[20:60, 30:60] = True  # the object in A, standing on plane 0 below y = 60
    poly_a = np.array([[30.0, 20.0], [59.0, 20.0], [59.0, 59.0], [30.0, 59.0]])
    mask_b = np.zeros((100, 100), bool)
    mask_b[10:70, 20:55] = True  # in B it covers A's bottom-left corner, not the bottom-right one
    poly_b = np.array([[20.0, 10.0], [54.0, 10.0], [54.0, 69.0], [20.0, 69.0]])
    labels = np.full((100, 100), -1, np.int8)
    labels[60:, :] = 0  # plane 0 is confirmed below the object only
    in_b = poly_a.copy()  # the plane's homography is the identity here
    off = outline_distance(in_b, poly_b)
    found = hidden_contacts(poly_a, mask_a, in_b, off, mask_b, labels, 0, 2.0)
    # top corners: inside B's silhouette but with no plane beside them; bottom right: its
    # transfer is outside B's silhouette (B sees it, or sees past it); bottom left: hidden in B
    np.testing.assert_array_equal(found, [False, False, False, True])
    assert not hidden_contacts(poly_a, mask_a, in_b, off, mask_b, None, 0, 2.0).any()
    # shallow: within depth_px of B's outline, the outline matching's job, not this one's
    assert not hidden_contacts(poly_a, mask_a, in_b, off, mask_b, labels, 0, 15.0)[3]


def test_face_corners_snap_onto_silhouette_vertices_within_the_radius():
    from pipeline.objects import onto_silhouette_corners

    vertices = np.array([[10.0, 10.0], [50.0, 10.0], [50.0, 40.0]])
    corners = np.array([[13.0, 12.0], [30.0, 25.0], [50.0, 46.0]])
    before = corners.copy()
    out = onto_silhouette_corners(corners, vertices, 5.0)
    # within 5 px of a vertex: on it; inside the silhouette, or 6 px off: left alone
    np.testing.assert_array_equal(out, [[10.0, 10.0], [30.0, 25.0], [50.0, 46.0]])
    np.testing.assert_array_equal(corners, before)
    np.testing.assert_array_equal(onto_silhouette_corners(corners, vertices, 0.0), corners)
    # two corners near one vertex: the nearer takes it, the other stays where it is
    pair = np.array([[6.0, 10.0], [11.0, 10.5]])
    np.testing.assert_array_equal(onto_silhouette_corners(pair, vertices, 5.0), [[6.0, 10.0], [10.0, 10.0]])
    assert onto_silhouette_corners(np.zeros((0, 2)), vertices, 5.0).shape == (0, 2)


def test_recut_regions_keeps_a_view_whose_recut_loses_the_object():
    from pipeline.objects import recut_regions

    image = np.full((40, 40, 3), 128, np.uint8)  # no colour to tell object from floor
    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:30] = True
    region = (mask, mask.copy())
    assert recut_regions(image, image, region, 0) is region
    out = recut_regions(image, image, region, 4)
    assert all(m.any() for m in out) and all(m.shape == mask.shape for m in out)


def test_feet_fitted_beside_the_faces_are_the_recut_regions_and_their_polygons(box):
    """The run recuts the feet and fits their polygons in a thread beside the faces and the
    epipole (recut_and_fit); that is recut_regions and silhouette_polygon, as the vertices
    step would make them, in both views and with no recut (foot_band_px 0)."""
    from pipeline.objects import recut_and_fit, recut_regions, silhouette_polygon

    img_a, img_b = (cv2.imread(str(p)) for p in box)
    yy, xx = np.mgrid[:img_a.shape[0], :img_a.shape[1]]
    mask = (abs(xx - 320) < 60) & (abs(yy - 260) < 50)
    region = (mask, np.roll(mask, 7, axis=1))
    for band in (0, 4):
        config = resolve(assignments=[f"detect.foot_band_px={band}"])
        feet, polys = recut_and_fit(img_a, img_b, region, config)
        want = recut_regions(img_a, img_b, region, band)
        assert all(np.array_equal(f, w) for f, w in zip(feet, want)) and (feet is region) == (band == 0)
        for poly, foot in zip(polys, want):
            alone = silhouette_polygon(foot, config)
            assert poly.vertices.tobytes() == alone.vertices.tobytes() and poly.hausdorff_px == alone.hausdorff_px


def test_cli_rejects_bad_foot_and_snap_values(tmp_path, box, capsys):
    for setting in ("detect.foot_band_px=2.5", "detect.foot_band_px=-1", "detect.corner_snap_px=abc",
                    "detect.corner_snap_px=30"):
        out = tmp_path / "o"
        assert main(["run", str(box[0]), str(box[1]), "--out", str(out), "--set", setting]) == 2, setting
        assert setting.split("=")[0] in _one_line(capsys.readouterr().err)
        assert not out.exists()


def test_a_region_filling_little_of_its_hull_is_left_out_with_a_warning():
    from detectors.silhouettes import fill_convex
    from pipeline.detection import Detection
    from pipeline.objects import is_solid_silhouette

    square = np.zeros((80, 80), bool)
    square[20:60, 20:60] = True
    ring = square & ~(np.pad(np.ones((30, 30), bool), 25) > 0)  # a 5 px frame: floor taken with a box
    det = Detection()
    assert is_solid_silhouette((square, square), (fill_convex(square), fill_convex(square)), det, 0)
    assert not det.warnings
    assert not is_solid_silhouette((square, ring), (fill_convex(square), fill_convex(ring)), det, 1)
    assert len(det.warnings) == 1 and "object1" in det.warnings[0] and "100% / 44%" in det.warnings[0]


def test_noisy_photos_give_the_face_corners_epipole(tmp_path):
    """multi_objects with sensor noise of sd 8 (bench/auto_degradation.py's pair): 15 face corners of
    three objects agree with the cameras' epipole within 3 px, but no unweighted hypothesis came
    near it and 6 corners of one face chose a direction 8 degrees off, which the tangency
    rejected. With the hypotheses weighted by parallax the run completes on the right epipole."""
    from pipeline.api import run_and_save
    from pipeline.stability import degrade

    sc = load_scene("multi_objects")
    paths = []
    for k, src in enumerate((sc.image_a_path, sc.image_b_path)):
        paths.append(tmp_path / f"{'ab'[k]}.png")
        cv2.imwrite(str(paths[-1]), degrade(cv2.imread(str(src)), "noise", 8.0, seed=k))
    result = run_and_save(paths[0], paths[1], tmp_path / "out", config=resolve())
    epipole = result.report["detection"]["epipole"]
    assert epipole["source"] == "object face corners" and epipole["support"] >= 12
    e = np.asarray(result.report["epipole_b"], float)
    truth = np.append(sc.cameras["b"].project(sc.cameras["a"].centre[None])[0], 1.0)
    c = np.array([sc.width / 2, sc.height / 2])
    d1, d2 = e[:2] - c * e[2], truth[:2] - c * truth[2]
    assert np.degrees(np.arccos(min(1.0, abs(d1 @ d2) / np.linalg.norm(d1) / np.linalg.norm(d2)))) < 2.0
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.85  # 0.896 / 0.865


def test_a_floor_blob_from_blurred_photos_is_not_modelled(tmp_path):
    """Blur of 3 px, colour models at half size: the cut takes a ring of floor with the box, as a
    region of its own (39% of its hull). Left out with a warning, the box alone casts the shadow
    (BENCHMARKS.md §7c; modelled, the blob gave 0.652 / 0.529 any-shadow IoU with no warning
    about it); its dense gamma finds no vertex off the plane either. At the default model
    size (0.35) the ring joins the box itself: the one region is too hollow to be a solid,
    and the run stops and says so."""
    from pipeline.api import run_and_save
    from pipeline.auto import AutoFailure

    sc = load_scene("box_markers")
    paths = _blurred_pair(sc, 3.0, tmp_path)
    result = run_and_save(paths[0], paths[1], tmp_path / "out",
                          config=resolve(assignments=["detect.regions.grabcut_model_scale=0.5"]))
    assert any("convex hull" in w and "not modelled from its corners" in w for w in result.report["warnings"])
    # nor from its gamma: the blurred floor has no parallax
    blob, box = result.report["detection"]["objects"]
    assert blob["model"] == "sheet" and blob["gamma_model"]["on_both_outlines"] == 0
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.75
    with pytest.raises(AutoFailure, match="1 too hollow to be a solid"):
        run_and_save(paths[0], paths[1], tmp_path / "default", config=resolve())
    assert json.loads((tmp_path / "default" / "report.json").read_text())["status"] == "failed"


def test_unequal_camera_heights_come_from_the_marker_squares(tmp_path):
    """unequal_heights: the cameras' heights differ (ratio 0.6); each view's marker squares give
    its focal length, and with it the height ratio (BENCHMARKS.md §7b: 0.639, MAE 0.040 / 0.022)."""
    from threadpoolctl import threadpool_info

    from pipeline.api import run_and_save

    sc = load_scene("unequal_heights")
    pools = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    after = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    # the run's thread limits are undone (a library the run loads first, such as torch's
    # OpenMP when this test runs alone, adds a pool of its own)
    assert {k: after[k] for k in pools} == pools
    assert result.report["stability"]["checked"]  # the check that ran beside the writes is reported
    assert result.report["height_ratio_source"] == "marker squares"
    assert abs(result.report["height_ratio"] - 0.6) < 0.06
    assert set(result.report["detection"]["focal_px"]) == {"a", "b"}
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.05


def test_marker_intrinsics_need_squares_in_both_views_that_agree():
    from pipeline.auto import Detection, marker_intrinsics

    det = Detection()
    assert marker_intrinsics(det, ((480, 640), (480, 640))) is None and not det.warnings  # no markers
    square = np.array([[[300.0, 200], [340, 200], [340, 240], [300, 240]]])  # head-on: no focal length
    det = Detection(squares=(square, square))
    assert marker_intrinsics(det, ((480, 640), (480, 640))) is None
    assert len(det.warnings) == 1 and "assuming equal camera heights" in det.warnings[0]


def test_a_marker_plane_keeps_a_bounded_spread_of_its_matches_and_fits_on_all():
    from detectors.types import Matches
    from pipeline.planes import PLANE_POINTS, _plane_from_points
    from shadow.homography import transfer_error

    rng = np.random.default_rng(3)
    H = np.array([[0.9, 0.05, 12.0], [-0.03, 1.1, -7.0], [1e-4, 2e-4, 1.0]])
    def to_b(x):
        m = np.c_[x, np.ones(len(x))] @ H.T
        return m[:, :2] / m[:, 2:]
    corners = np.array([[100.0, 100], [140, 100], [140, 140], [100, 140]])
    xa = rng.uniform(0, 600, (700, 2))
    xb = to_b(xa) + rng.normal(0, 0.3, xa.shape)
    matches = Matches(xa, xb, np.ones(700), np.arange(700), np.arange(700))
    plane, near = _plane_from_points("markers 0", [f"m0_{k}" for k in range(4)], corners, to_b(corners), matches,
                                     np.zeros(700, bool), 2.0)
    assert near.sum() == plane.matches == 700
    assert len(plane.x_a) == 4 + PLANE_POINTS and len(set(plane.ids)) == len(plane.ids)
    assert np.median(transfer_error(plane.H_ab, xa, to_b(xa))) < 0.05  # fitted on all 704 points


@pytest.mark.parametrize("model_scale", [0.3, 0.4])
def test_slab_completes_at_other_colour_model_resolutions(tmp_path, model_scale):
    """slab at detect.regions.grabcut_model_scale 0.3 and 0.4 (default 0.35; both failed before): the box's two side faces,
    merged in one outline (the right one a sliver in B), get a spurious vertex and never agree
    within 3 px; the top face alone supports the epipole, and the refit must not lose it to the
    sides' wrong matching (it did: "no face corners agree on an epipole"). The scores stay near those
    of the default (0.922 / 0.942 IoU, 0.047 / 0.039 MAE): 0.915 / 0.932, 0.051 / 0.042 at 0.3 and
    0.921 / 0.933, 0.048 / 0.041 at 0.4. One face's four corners pin the epipole's direction to
    2-3 degrees but not its distance, so which of the equally supported refits the tangency picks
    moves the scores by about 0.005 (0.926 / 0.936, 0.046 / 0.041 at 0.3 with unweighted hypotheses)."""
    from pipeline.api import run_and_save

    sc = load_scene("slab")
    # the face corners' own epipole, not the parallax fit that replaces it by default (test_epipole)
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out",
                          config=resolve(assignments=[f"detect.regions.grabcut_model_scale={model_scale}",
                                                      "detect.parallax.prefer_when_disagreeing=false"]))
    assert result.report["detection"]["epipole"]["source"] == "object face corners"
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.9
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.055


def test_a_run_without_the_refinement_never_imports_torch(tmp_path):
    """torch is 1.4 s of the cold CLI's imports and only the refinement needs it: the `fast`
    preset's automatic run (refinement off) leaves it unimported (in a fresh interpreter)."""
    import subprocess
    import sys
    from pathlib import Path

    sc = load_scene("box_markers")
    code = ("import sys; from pipeline.api import run_and_save; from pipeline.config import resolve; "
            f"r = run_and_save({str(sc.image_a_path)!r}, {str(sc.image_b_path)!r}, "
            f"{str(tmp_path / 'out')!r}, config=resolve('fast')); "
            "assert r.report['stability']['checked']; print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[2], timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "False"


def test_the_off_plane_fallback_detects_with_the_configured_contrast(tmp_path, monkeypatch):
    """curved has no face corners that agree, so its epipole falls back to descriptor matches near
    the objects: that detection takes detect.features.contrast_threshold from the config (not a fixed
    0.01), and the run still fails with its one line."""
    import pipeline.objects as objects
    from pipeline.api import run_and_save
    from pipeline.auto import AutoFailure

    seen = []
    real = objects.detect_and_match

    def spy(img_a, img_b, backend, options, **masks):
        seen.append((options.contrast_threshold, bool(masks)))
        return real(img_a, img_b, backend, options, **masks)

    monkeypatch.setattr(objects, "detect_and_match", spy)
    sc = load_scene("curved")
    with pytest.raises(AutoFailure, match="descriptor matches on the objects"):
        run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out",
                     config=resolve(assignments=["detect.features.contrast_threshold=0.02"]))
    assert seen == [(0.02, True)]


@pytest.mark.parametrize("max_planes", [1, 2])
def test_max_planes_caps_the_marker_planes_too(max_planes):
    """room_corner has three marker planes (floor and two walls). detect.planes.max_planes caps the
    marker planes as well as the MAGSAC planes: the planes of the most markers are kept and each
    one left out is a warning."""
    from pipeline.detection import Detection
    from pipeline.planes import find_planes

    sc = load_scene("room_corner")
    a, b = cv2.imread(str(sc.image_a_path)), cv2.imread(str(sc.image_b_path))
    ids = ["markers 14,16", "markers 17,18", "markers 10"]  # two, two and one marker
    assert [p.id for p in find_planes(a, b, resolve(), Detection())[0]] == ids
    det = Detection()
    planes = find_planes(a, b, resolve(assignments=[f"detect.planes.max_planes={max_planes}"]), det)[0]
    assert [p.id for p in planes] == ids[:max_planes]
    assert [w for w in det.warnings if "max_planes" in w] == [
        f"plane of {i} left out: detect.planes.max_planes is {max_planes}" for i in ids[max_planes:]]


def _jpeg_with_orientation(image: np.ndarray, path, orientation: int) -> None:
    """``image`` as a JPEG whose EXIF block holds only an Orientation tag (how phones store
    photos taken upright: the pixels sideways, and the tag saying how to turn them)."""
    import struct

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    ifd = struct.pack(">H", 1) + struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    payload = b"Exif\x00\x00" + b"MM\x00\x2a" + struct.pack(">I", 8) + ifd
    data = buf.tobytes()
    path.write_bytes(data[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + data[2:])


@pytest.mark.parametrize("gray", [False, True])
def test_a_jpeg_is_read_turned_as_its_exif_orientation_says(tmp_path, gray):
    """Orientation 6 (turn 90 degrees clockwise to view): read_image returns the viewed image,
    the same pixels as the stored ones turned; orientation 1 and other formats are read as stored."""
    from pipeline.imageio import read_image

    img = np.random.default_rng(0).integers(0, 256, (30, 50, 3), dtype=np.uint8)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if gray else img
    _jpeg_with_orientation(img, tmp_path / "side.jpg", 6)
    _jpeg_with_orientation(img, tmp_path / "upright.jpg", 1)
    stored = cv2.imread(str(tmp_path / "upright.jpg"), cv2.IMREAD_UNCHANGED)
    assert stored.shape == img.shape
    assert np.array_equal(read_image(tmp_path / "upright.jpg"), stored)
    assert np.array_equal(read_image(tmp_path / "side.jpg"), np.rot90(stored, -1))
    bgra = np.dstack([img if not gray else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), np.full(img.shape[:2], 9, np.uint8)])
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    assert np.array_equal(read_image(tmp_path / "a.png"), bgra)


def test_a_sideways_phone_pair_gives_an_upright_shadow(tmp_path, capsys):
    """box_markers stored turned a quarter left, with the tag that turns it back: the run sees the
    photos as a viewer does, and its shadow scores against the upright truth (0.948 / 0.976 IoU,
    0.017 / 0.012 MAE at JPEG quality 95); read as stored, the outputs would be sideways."""
    sc = load_scene("box_markers")
    paths = []
    for name, src in zip("ab", (sc.image_a_path, sc.image_b_path)):
        paths.append(tmp_path / f"{name}.jpg")
        _jpeg_with_orientation(np.ascontiguousarray(np.rot90(cv2.imread(str(src)), 1)), paths[-1], 6)
    assert main(["run", str(paths[0]), str(paths[1]), "--out", str(tmp_path / "o")]) == 0
    assert cv2.imread(str(tmp_path / "o" / "shadowed_a.png")).shape == (sc.height, sc.width, 3)
    views = evaluate_run(tmp_path / "o", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.9
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.05


@pytest.mark.parametrize("gains", [(1.15, 1.15, 1.15), (0.9, 1.0, 1.1)])
def test_a_pair_exposed_differently_is_matched_before_the_colours_are_compared(tmp_path, gains):
    """box_markers with B exposed 15 % brighter, or white-balanced warmer: phones set both per
    shot. The plane-consistency test compares A with B warped onto it level by level, so with the
    exposure unmatched the floor fails it and the run stops ("no object could be modelled", or an
    unreliable epipole, on every bundled scene but room_corner).
    B's gains onto A are measured on the plane (0.872 for 1.15), B is brought to A for the object steps, and
    the shadow scores near the equal pair's (0.958 / 0.985, MAE 0.026 / 0.010): 0.946 / 0.983 and
    0.023 / 0.012 at 1.15, 0.968 / 0.986 and 0.019 / 0.008 with the warmer balance."""
    from pipeline.api import run_and_save

    sc = load_scene("box_markers")
    b = np.clip(cv2.imread(str(sc.image_b_path)).astype(np.float64) * np.array(gains), 0, 255).round().astype(np.uint8)
    cv2.imwrite(str(tmp_path / "b.png"), b)
    result = run_and_save(sc.image_a_path, tmp_path / "b.png", tmp_path / "out", config=resolve())
    exposure = result.report["detection"]["exposure"]
    assert exposure["applied"] and np.allclose(exposure["gains_b_to_a"], 1.0 / np.array(gains), rtol=0.01)
    assert not any("saturated" in w for w in result.warnings)  # 2 % more of B clipped at most
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.9
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.05
    # the photos written keep their own colours: B's lit pixels are B's
    lit = np.load(tmp_path / "out" / "visibility_b.npy") >= 1.0
    assert np.array_equal(cv2.imread(str(tmp_path / "out" / "shadowed_b.png"))[lit], b[lit])


def test_matched_exposure_applies_plausible_gains_only():
    """A plane seen alike: B darker by 0.8 is brought to A, and reported; B a third of A (more
    than a stop) is taken for a failed measurement: reported, warned, and not applied."""
    from pipeline.detection import Detection
    from pipeline.planes import FoundPlane, matched_exposure

    rng = np.random.default_rng(3)
    a = cv2.GaussianBlur(rng.integers(60, 200, (240, 320, 3), dtype=np.uint8), (0, 0), 2.0)
    plane = FoundPlane("p", np.eye(3), (), np.zeros((0, 2)), np.zeros((0, 2)), 0, 100)
    det = Detection()
    b = (a.astype(np.float64) * 0.8).round().astype(np.uint8)
    out = matched_exposure(a, b, [plane], det)
    assert det.exposure["applied"] and np.allclose(det.exposure["gains_b_to_a"], 1.25, rtol=0.01)
    assert np.abs(out.astype(int) - a).max() <= 2 and not det.warnings
    det = Detection()
    dim = a // 3
    assert matched_exposure(a, dim, [plane], det) is dim
    assert not det.exposure["applied"] and "outside 0.5-2.0" in det.warnings[0]
    det = Detection()
    same = a.copy()
    assert matched_exposure(a, same, [plane], det) is same  # equal exposures: B itself, untouched
    assert det.exposure == {"gains_b_to_a": [1.0, 1.0, 1.0], "plane": "p", "applied": False}


def test_a_brighter_b_that_clips_is_warned(tmp_path):
    """B 1.3 times brighter saturates 8.5 % of box_markers' B (0.6 % of A): no gain brings those
    colours back, and at that gain three bundled scenes get wrong shadows, so the run says so."""
    from pipeline.api import run_and_save

    sc = load_scene("box_markers")
    b = np.clip(cv2.imread(str(sc.image_b_path)).astype(np.float64) * 1.3, 0, 255).round().astype(np.uint8)
    cv2.imwrite(str(tmp_path / "b.png"), b)
    result = run_and_save(sc.image_a_path, tmp_path / "b.png", tmp_path / "out", config=resolve())
    assert result.report["detection"]["exposure"]["b_clipped"] == pytest.approx(0.079, abs=0.005)
    # its saturated corners split the four floor markers into two groups: one plane still
    assert [p["markers"] for p in result.report["detection"]["planes"]] == [4]
    assert any("B is brighter than A" in w and "8% more of its pixels are saturated" in w for w in result.warnings)
