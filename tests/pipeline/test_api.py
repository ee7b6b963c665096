"""The Python API (``pipeline.synthesize``) and the output folder's guarantees: nothing
written unless asked, never over an input, never over another run without a flag."""

import hashlib
import json
import os

import cv2
import numpy as np
import pytest

import pipeline
from pipeline import synthetic as syn
from pipeline.api import DetectionFailed, Report, ShadowResult, run_and_save, synthesize
from pipeline.cli import main
from pipeline.detection import AutoFailure
from pipeline.points_io import InputError, points_document
from tests.conftest import scene


@pytest.fixture
def pair(tmp_path):
    """A synthetic pair on disk (two renders of a physical 3D scene and its points file), and the arrays."""
    sc = scene("slab")
    folder = tmp_path / "photos"
    folder.mkdir()
    paths = {"a": folder / "a.png", "b": folder / "b.png", "points": folder / "points.json"}
    images = [syn.render_flat(sc, v) for v in (0, 1)]
    for key, image in zip("ab", images):
        cv2.imwrite(str(paths[key]), image)
    paths["points"].write_text(json.dumps(points_document(syn.correspondences(sc), sc.intrinsics())))
    return paths, images


def digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_synthesize_returns_arrays_and_a_typed_report_and_writes_nothing(pair, tmp_path, monkeypatch):
    paths, images = pair
    monkeypatch.chdir(tmp_path)
    before = {p for p in tmp_path.rglob("*")}
    copies = [im.copy() for im in images]
    result = synthesize(images[0], images[1], points=paths["points"])
    assert {p for p in tmp_path.rglob("*")} == before  # nothing written
    assert all(np.array_equal(im, c) for im, c in zip(images, copies))  # inputs untouched
    assert isinstance(result, ShadowResult) and isinstance(result.report, Report)
    for vis, shaded, image in zip(result.visibility, result.shadowed, images):
        assert vis.shape == image.shape[:2] and vis.dtype == np.float32
        assert shaded.shape == image.shape and shaded.dtype == image.dtype
        assert 0 <= vis.min() < 0.5 and vis.max() <= 1  # a shadow is drawn
        assert np.array_equal(shaded[vis >= 1], image[vis >= 1])  # lit pixels keep their values
    report = result.report
    assert report.mode == "points" and report["status"] == "ok" and report.method == "exact"
    assert report.views[0].shadow_pixels > 0 and (report.views[0].width, report.views[0].height) == (200, 150)
    assert report.planes[0].homography_ab.shape == (3, 3) and report.height_ratio > 0
    assert report.as_dict()["views"]["a"]["shadow_pixels"] == report.views[0].shadow_pixels


def test_paths_and_arrays_give_the_same_shadow(pair):
    paths, images = pair
    from_paths = synthesize(paths["a"], paths["b"], points=paths["points"], config="fast")
    from_arrays = synthesize(*images, points=json.loads(paths["points"].read_text()), config="fast")
    for x, y in zip(from_paths.visibility, from_arrays.visibility):
        assert np.allclose(x, y, atol=1e-6)


def test_the_package_exports_the_api():
    assert pipeline.synthesize is synthesize and "synthesize" in pipeline.__all__
    with pytest.raises(AttributeError):
        _ = pipeline.not_a_name


@pytest.mark.parametrize("bad, what", [(np.zeros((4, 4, 2), np.uint8), "shape"), (np.zeros((9, 9), np.float32), "float32"),
                                       (np.zeros((1, 9), np.uint8), "2x2"), (3, "path or a numpy array")])
def test_bad_image_arrays_are_input_errors(pair, bad, what):
    paths, images = pair
    with pytest.raises(InputError, match=what):
        synthesize(bad, images[1], points=paths["points"])


def test_save_writes_the_outputs_and_refuses_a_used_folder(pair, tmp_path):
    paths, _ = pair
    result = synthesize(paths["a"], paths["b"], points=paths["points"], config="fast")
    out = result.save(tmp_path / "out")
    assert sorted(p.name for p in out.iterdir()) == sorted(result.files())
    first = digest(out)
    with pytest.raises(InputError, match="already holds a run's outputs.*--overwrite"):
        result.save(out)
    assert digest(out) == first
    (out / "points.json").write_text("{}")  # a stale output of another kind of run
    result.save(out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == sorted(result.files())  # the stale file is gone


@pytest.mark.parametrize("spelling", ["plain", "dot", "dotdot", "symlink"])
def test_an_output_never_replaces_an_input(pair, tmp_path, spelling):
    """A photo named like an output, in the output folder named four ways."""
    paths, _ = pair
    folder = paths["a"].parent
    victim = folder / "shadowed_a.png"
    os.replace(paths["a"], victim)
    out = {"plain": folder, "dot": folder / ".", "dotdot": folder / ".." / folder.name, "symlink": tmp_path / "link"}[spelling]
    if spelling == "symlink":
        out.symlink_to(folder, target_is_directory=True)
    before = digest(folder)
    for overwrite in (False, True):
        with pytest.raises(InputError, match="would replace the input"):
            run_and_save(victim, paths["b"], out, points=paths["points"], config="fast", overwrite=overwrite)
    assert digest(folder) == before


def test_the_cli_refuses_to_replace_its_inputs_in_run_and_batch(pair, capsys):
    paths, _ = pair
    folder = paths["a"].parent
    points = folder / "report.json"  # a points file named as a run's report
    os.replace(paths["points"], points)
    before = digest(folder)
    code = main(["run", str(paths["a"]), str(paths["b"]), "--points", str(points), "--out", str(folder / "." / "."),
                 "--overwrite"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "would replace the input" in err
    os.replace(points, paths["points"])
    before = digest(folder)
    # batch into the batch folder's parent, detecting: the pair's points.json would be replaced
    code = main(["batch", str(folder), "--out", str(folder.parent), "--detect", "--overwrite"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "would replace the input" in err
    assert digest(folder) == before


def test_the_cli_refuses_a_config_file_in_the_output_folder(pair, tmp_path, capsys):
    paths, _ = pair
    out = tmp_path / "out"
    out.mkdir()
    (out / "config.toml").write_text('[shadow]\nstrength = 0.5\n')
    code = main(["run", str(paths["a"]), str(paths["b"]), "--points", str(paths["points"]), "--out", str(out),
                 "--config", str(out / "config.toml"), "--overwrite"])
    assert code == 2 and "would replace the input" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["config.toml"]


def test_the_cli_reuses_an_output_folder_only_with_overwrite(pair, tmp_path, capsys):
    paths, _ = pair
    args = ["run", str(paths["a"]), str(paths["b"]), "--points", str(paths["points"]), "--out", str(tmp_path / "out"),
            "--preset", "fast"]
    assert main(args) == 0
    first = digest(tmp_path / "out")
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err
    assert digest(tmp_path / "out") == first
    assert main([*args, "--overwrite"]) == 0


def test_batch_reuses_an_output_folder_only_with_overwrite(pair, tmp_path, capsys):
    paths, _ = pair
    args = ["batch", str(paths["a"].parent.parent), "--out", str(tmp_path / "out"), "--preset", "fast"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_demo_reuses_an_output_folder_only_with_overwrite(tmp_path, capsys):
    args = ["demo", "--points", "--out", str(tmp_path / "demo"), "--preset", "fast"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_a_failed_detection_carries_its_diagnostics(pair, tmp_path, monkeypatch):
    import pipeline.auto as auto

    def fails(*args, **kwargs):
        raise AutoFailure("no plane: 3 matches, 8 needed")

    paths, _ = pair
    monkeypatch.setattr(auto, "detect_correspondences", fails)
    with pytest.raises(DetectionFailed, match="no plane") as caught:
        synthesize(paths["a"], paths["b"])
    assert not (tmp_path / "diag").exists()
    caught.value.save(tmp_path / "diag")
    report = json.loads((tmp_path / "diag" / "report.json").read_text())
    assert report["status"] == "failed" and report["error"] == "no plane: 3 matches, 8 needed"
    assert sorted(p.name for p in (tmp_path / "diag").iterdir()) == sorted(caught.value.files())
    with pytest.raises(DetectionFailed):  # run_and_save saves them, then raises
        run_and_save(paths["a"], paths["b"], tmp_path / "saved")
    assert json.loads((tmp_path / "saved" / "report.json").read_text())["status"] == "failed"


def test_a_detected_run_that_shades_nothing_fails_and_says_so(tmp_path, monkeypatch):
    """Every modelled object's shadow falls where nothing receives it: the run does not exit 0
    with an empty result, it fails with its diagnostics."""
    import pipeline.auto as auto
    from pipeline.scenes import load_scene

    monkeypatch.setattr(auto, "lit_off_the_model", lambda visibility, labels, modelled: np.ones_like(visibility))
    sc = load_scene("box_markers")
    with pytest.raises(DetectionFailed, match="no shadow drawn: 1 object"):
        run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config="fast")
    assert json.loads((tmp_path / "out" / "report.json").read_text())["status"] == "failed"
    assert not (tmp_path / "out" / "shadowed_a.png").exists()


def test_an_object_whose_triangles_face_none_of_its_pixels_shades_nothing():
    """The Middlebury motorcycle's bottom-right quarter: a convex sliver reaches a few plane
    pixels, but none of its casting triangles faces them; the run completes."""
    from skimage.data import stereo_motorcycle

    left, right, _ = stereo_motorcycle()
    a, b = (np.ascontiguousarray(im[250:, 370:, ::-1]) for im in (left, right))
    result = synthesize(a, b, config="fast")
    assert result.report.mode == "detected" and result.visibility[0].shape == a.shape[:2]


def test_demo_never_replaces_its_scenes_files(tmp_path, capsys):
    """The demo's output folder set to a copy of the bundled scene: its points.json is an
    output of a detected run, and is refused even with --overwrite."""
    import shutil

    from pipeline.scenes import load_scene

    scene_dir = tmp_path / "box_markers"
    shutil.copytree(load_scene("box_markers").path, scene_dir)
    before = digest(scene_dir)
    code = main(["demo", "--scene", str(scene_dir), "--out", str(scene_dir), "--overwrite", "--preset", "fast"])
    assert code == 2 and "would replace the input" in capsys.readouterr().err
    assert digest(scene_dir) == before
