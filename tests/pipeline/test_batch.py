import csv
import json

import cv2
import pytest

from pipeline import synthetic as syn
from pipeline.cli import main
from pipeline.points_io import points_document
from tests.conftest import scene


def make_pair(folder, kind):
    sc = scene(kind)
    folder.mkdir(parents=True)
    for v, key in enumerate("ab"):
        cv2.imwrite(str(folder / f"{key}.png"), syn.render_flat(sc, v))
    (folder / "points.json").write_text(json.dumps(points_document(syn.correspondences(sc), sc.intrinsics())))


@pytest.mark.parametrize("workers", [1, 2])
def test_batch_reports_every_pair_and_survives_a_failing_one(tmp_path, workers, capsys):
    root = tmp_path / "pairs"
    make_pair(root / "p1", "box")
    make_pair(root / "p2", "wall")
    make_pair(root / "broken", "box")
    (root / "broken" / "points.json").write_text("{")
    out = tmp_path / "out"
    assert main(["batch", str(root), "--out", str(out), "--workers", str(workers)]) == 1
    rows = list(csv.DictReader(open(out / "summary.csv")))
    status = {r["pair"]: r for r in rows}
    assert set(status) == {"p1", "p2", "broken"}
    assert status["p1"]["status"] == "ok" and int(status["p1"]["shadow_pixels_a"]) > 0
    assert status["p2"]["status"] == "ok" and status["p2"]["planes"] == "2"
    assert status["broken"]["status"] == "error" and "not valid JSON" in status["broken"]["message"]
    assert (out / "p1" / "visibility_a.npy").is_file() and not (out / "broken").exists()
    assert "pair 'broken' failed" in capsys.readouterr().err


def test_batch_of_an_empty_folder_is_an_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no pairs" in capsys.readouterr().err


def test_batch_detects_pairs_without_points(tmp_path, capsys):
    """No points.json: the pair goes through the automatic run; a detection failure is its row's status."""
    import shutil

    from pipeline.scenes import load_scene
    from tests.pipeline.test_auto import _plane_only_pair

    root = tmp_path / "pairs"
    sc = load_scene("box_markers")
    (root / "box").mkdir(parents=True)
    shutil.copy(sc.image_a_path, root / "box" / "a.png")
    shutil.copy(sc.image_b_path, root / "box" / "b.png")
    (root / "bare").mkdir()
    for name, img in zip("ab", _plane_only_pair()):
        cv2.imwrite(str(root / "bare" / f"{name}.png"), img)
    out = tmp_path / "out"
    assert main(["batch", str(root), "--out", str(out)]) == 1
    rows = {r["pair"]: r for r in csv.DictReader(open(out / "summary.csv"))}
    assert rows["box"]["status"] == "ok" and rows["box"]["mode"] == "detected"
    assert float(rows["box"]["t_detection"]) > 0 and int(rows["box"]["matches"]) > 30
    assert rows["bare"]["status"] == "detection failed" and "no object" in rows["bare"]["message"]
    assert (out / "bare" / "report.json").is_file() and not (out / "bare" / "visibility_a.npy").exists()
    assert "pair 'bare' failed" in capsys.readouterr().err


def test_batch_workers_are_never_forked_from_the_run():
    from pipeline.batch import _worker_context

    # a run's thread pools would be copied half-held into a forked child
    assert _worker_context().get_start_method() in ("forkserver", "spawn")
