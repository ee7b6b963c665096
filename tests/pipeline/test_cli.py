import hashlib
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pipeline import synthetic as syn
from pipeline.cli import main
from pipeline.config import resolve
from pipeline.points_io import points_document
from tests.conftest import scene, truth


@pytest.fixture
def pair(tmp_path):
    """A synthetic pair on disk: two images and the points file, made from a 3D scene."""
    sc = scene("slab")
    corr = syn.correspondences(sc)
    paths = {"a": tmp_path / "a.png", "b": tmp_path / "b.png", "points": tmp_path / "points.json"}
    for v, key in enumerate("ab"):
        cv2.imwrite(str(paths[key]), syn.render_flat(sc, v))
    paths["points"].write_text(json.dumps(points_document(corr, sc.intrinsics())))
    return paths


def digest(paths):
    return {k: hashlib.sha256(p.read_bytes()).hexdigest() for k, p in paths.items()}


def run_cli(pair, out, *extra):
    return main(["run", str(pair["a"]), str(pair["b"]), "--points", str(pair["points"]), "--out", str(out), *extra])


def test_run_writes_the_output_contract(pair, tmp_path):
    before = digest(pair)
    out = tmp_path / "out"
    assert run_cli(pair, out) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(("visibility_a.npy", "visibility_b.npy", "shadowed_a.png",
                                                        "shadowed_b.png", "report.json", "config.toml"))
    assert digest(pair) == before  # inputs untouched
    report = json.loads((out / "report.json").read_text())
    for view in (0, 1):
        vis = np.load(out / f"visibility_{'ab'[view]}.npy")
        assert vis.dtype == np.float32 and vis.shape == (150, 200)
        ref = truth("slab", view)
        valid = np.isfinite(ref)
        assert np.all(vis[~valid] == 1.0) and vis.min() >= 0 and vis.max() <= 1
        assert np.abs(vis - np.where(valid, ref, 1))[valid].max() <= 1e-3
    sc = scene("slab")
    world = np.c_[np.random.default_rng(0).uniform(-1, 1, (5, 2)), np.zeros(5)]
    H = np.array(report["planes"][0]["homography_ab"])
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    m = np.c_[xa, np.ones(5)] @ H.T
    assert np.allclose(m[:, :2] / m[:, 2:3], xb, atol=1e-6)  # maps view-A pixels to view-B pixels
    e_a = np.array(report["epipole_a"])
    ca = sc.cameras[0]
    true_e = ca.K @ (ca.R @ sc.cameras[1].centre + ca.t)
    assert np.linalg.norm(np.cross(e_a, true_e / np.linalg.norm(true_e))) < 1e-8
    assert {"load", "geometry", "visibility_a", "visibility_b", "composite"} <= set(report["timings_s"])
    inline = sum(v for k, v in report["timings_s"].items() if k != "stability")  # it runs beside the others
    assert inline <= report["total_s"] < inline + report["timings_s"]["stability"] + 1.0
    assert isinstance(report["warnings"], list)
    assert resolve(None, out / "config.toml") == resolve()


def test_shadowed_image_darkens_only_plane_pixels(pair, tmp_path):
    out = tmp_path / "out"
    assert run_cli(pair, out, "--strength", "1.0") == 0
    src = cv2.imread(str(pair["a"])).astype(float)
    dst = cv2.imread(str(out / "shadowed_a.png")).astype(float)
    vis = np.load(out / "visibility_a.npy")
    assert np.abs(dst - np.rint(src * vis[..., None])).max() <= 1
    labels, _ = syn.ray_cast(scene("slab"), 0)
    assert np.array_equal(dst[labels == -2], src[labels == -2])


@pytest.mark.parametrize("extra", [["--lights", "16"], ["--method", "paper", "--lights", "12"],
                                   ["--light-range=0.2,0.6", "--height-ratio", "1.3"]])
def test_run_options_are_recorded_in_the_config(pair, tmp_path, extra):
    out = tmp_path / "out"
    assert run_cli(pair, out, *extra) == 0
    config = resolve(None, out / "config.toml")
    report = json.loads((out / "report.json").read_text())
    if "--lights" in extra:
        assert not config.shadow.exact and config.shadow.lights == int(extra[extra.index("--lights") + 1])
    if "--height-ratio" in extra:
        assert report["height_ratio"] == 1.3 and report["light_range"] == [0.2, 0.6]


def corrupt(pair, tmp_path, what):
    if what == "missing image":
        return [str(tmp_path / "nope.png"), str(pair["b"]), "--points", str(pair["points"])], "not found"
    if what == "unreadable image":
        bad = tmp_path / "bad.png"
        bad.write_text("not an image")
        return [str(bad), str(pair["b"]), "--points", str(pair["points"])], "cannot read image"
    if what == "bad json":
        bad = tmp_path / "bad.json"
        bad.write_text('{"planes": [')
        return [str(pair["a"]), str(pair["b"]), "--points", str(bad)], "not valid JSON"
    if what == "paper exact":
        return [str(pair["a"]), str(pair["b"]), "--points", str(pair["points"]), "--method", "paper", "--exact"], "--exact needs"
    if what == "bad preset":
        return [str(pair["a"]), str(pair["b"]), "--points", str(pair["points"]), "--preset", "nope"], "unknown preset"
    raise AssertionError(what)


@pytest.mark.parametrize("what", ["missing image", "unreadable image", "bad json", "paper exact", "bad preset"])
def test_bad_input_is_one_line_and_leaves_nothing(pair, tmp_path, what, capsys):
    args, message = corrupt(pair, tmp_path, what)
    out = tmp_path / "out"
    before = digest(pair)
    assert main(["run", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err and err.startswith("shadowpair: error:")
    assert not out.exists()
    assert digest(pair) == before


def test_console_script_prints_no_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "run", str(tmp_path / "x.png"), str(tmp_path / "y.png"),
         "--points", "p.json", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1


def test_config_show_prints_a_preset(capsys):
    assert main(["config", "show", "--preset", "fast"]) == 0
    text = capsys.readouterr().out
    assert 'preset = "fast"' in text and "[shadow]" in text


def test_objects_without_parallax_are_a_clear_geometry_error(pair, tmp_path, capsys):
    doc = json.loads(pair["points"].read_text())
    for obj in doc["objects"]:
        obj["vertices"]["b"] = {}  # every vertex in one view only: nothing off the plane is matched
        obj["base"] = list(obj["vertices"]["a"])
    pair["points"].write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert run_cli(pair, out) == 2
    err = capsys.readouterr().err
    # The slab's own reference points still give parallax; what is missing is an
    # object vertex to tell the side of the plane the objects stand on.
    assert "no object vertex off its plane is seen in both views" in err and err.count("\n") == 1
    assert not out.exists()


def test_a_wrong_base_flag_is_warned(pair, tmp_path):
    doc = json.loads(pair["points"].read_text())
    doc["objects"][1]["base"].append(next(v for v in doc["objects"][1]["vertices"]["a"] if v not in doc["objects"][1]["base"]))
    pair["points"].write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert run_cli(pair, out) == 0
    report = json.loads((out / "report.json").read_text())
    assert any("off plane" in w for w in report["warnings"])


@pytest.mark.parametrize("kind", ["gray", "bgra", "uint16"])
def test_image_formats_are_kept(pair, tmp_path, kind):
    img = cv2.imread(str(pair["a"]))
    if kind == "gray":
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif kind == "bgra":
        img = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
        img[..., 3] = 77
    else:
        img = img.astype(np.uint16) * 257
    cv2.imwrite(str(pair["a"]), img)
    out = tmp_path / "out"
    assert run_cli(pair, out, "--strength", "1") == 0
    got = cv2.imread(str(out / "shadowed_a.png"), cv2.IMREAD_UNCHANGED)
    assert got.dtype == img.dtype and got.shape == img.shape
    vis = np.load(out / "visibility_a.npy")
    expect = img.astype(float) * (vis if img.ndim == 2 else vis[..., None])
    if kind == "bgra":
        expect[..., 3] = 77
    assert np.abs(got.astype(float) - np.rint(expect)).max() <= 1


def test_images_of_different_sizes_each_keep_their_own(pair, tmp_path):
    img = cv2.imread(str(pair["b"]))
    cv2.imwrite(str(pair["b"]), np.pad(img, ((0, 20), (0, 30), (0, 0))))  # extra margin: same pixel coordinates
    out = tmp_path / "out"
    assert run_cli(pair, out) == 0
    assert np.load(out / "visibility_b.npy").shape == (img.shape[0] + 20, img.shape[1] + 30)
    assert np.load(out / "visibility_a.npy").shape == img.shape[:2]


def test_demo_runs_the_automatic_job_and_scores_it(tmp_path, capsys):
    """``shadowpair demo`` (README command 1) detects everything on the bundled default scene."""
    from pipeline.evaluate import evaluate_run
    from pipeline.scenes import DEFAULT_SCENE, load_scene

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "everything detected" in printed and "iou_shadow" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "ok" and "detection" in report
    views = evaluate_run(out, load_scene(DEFAULT_SCENE))["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.9


def test_demo_with_known_points(tmp_path, capsys):
    from pipeline.evaluate import evaluate_run
    from pipeline.scenes import DEFAULT_SCENE, load_scene

    out = tmp_path / "demo"
    assert main(["demo", "--points", "--out", str(out)]) == 0
    assert "known points" in capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert "detection" not in report
    views = evaluate_run(out, load_scene(DEFAULT_SCENE))["views"]
    assert max(views[v]["mae_shadow"] for v in "ab") < 0.01
