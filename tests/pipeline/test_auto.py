"""The automatic run: input handling, failure reports, and the detection steps."""

import json

import cv2
import numpy as np
import pytest

from pipeline.auto import check_pair, detection_image, to_original
from pipeline.cli import EXIT_DETECTION_FAILED, main
from pipeline.config import ConfigError, resolve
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


def _one_line(err):
    lines = [l for l in err.strip().splitlines() if l]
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


def test_cli_failure_writes_the_diagnostics_only(tmp_path, box, capsys):
    """On the bundled box the epipole step cannot succeed yet: a clear failure with its report."""
    out = tmp_path / "out"
    code = main(["run", str(box[0]), str(box[1]), "--out", str(out)])
    err = _one_line(capsys.readouterr().err)
    if code == 0:  # detection improved: then the full output contract holds
        assert (out / "visibility_a.npy").exists() and (out / "overlay_a.png").exists()
        return
    assert code == EXIT_DETECTION_FAILED
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and report["error"] in err
    det = report["detection"]
    assert det["markers"]["a"] >= 4 and det["planes"][0]["markers"] >= 4
    assert det["counts"]["objects_paired"] == 1
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "overlay_a.png", "overlay_b.png", "report.json"]


def test_unknown_preset_and_bad_detect_values(tmp_path, box, capsys):
    assert main(["run", str(box[0]), str(box[1]), "--out", str(tmp_path / "o"), "--preset", "turbo"]) == 2
    assert "unknown preset 'turbo'" in _one_line(capsys.readouterr().err)
    with pytest.raises(ConfigError, match="opencv_sift"):
        resolve(None, None, ["detect.features=superpoint"])


def test_bad_toml_is_one_line(tmp_path, box, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[detect\nfeatures = 1")
    assert main(["run", str(box[0]), str(box[1]), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    _one_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_presets_set_the_detector_budget():
    assert resolve("fast").detect.max_side < resolve("balanced").detect.max_side < resolve("accurate").detect.max_side
