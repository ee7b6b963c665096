import csv

import pytest

from pipeline import bench
from pipeline.bench import (
    AUTO_STAGES,
    AutoCombo,
    Variant,
    auto_combos,
    auto_table,
    pareto_front,
    run_auto_bench,
    run_bench,
    summarise_auto,
    write_auto_chart,
)
from pipeline.cli import main
from shadow.scene import GeometryError


def test_pareto_front_keeps_only_undominated_points():
    pts = [(1.0, 0.5), (2.0, 0.1), (3.0, 0.2), (0.5, 0.9), (2.0, 0.1)]
    front = pareto_front(pts)
    assert 2 not in front and {0, 3} <= set(front)


def test_tiny_bench_scores_methods_against_the_truth(tmp_path):
    chosen = [Variant("sampled", 2, False), Variant("sampled", 8, False), Variant("exact", 0, False), Variant("paper", 8, False)]
    path = run_bench(tmp_path, ["box_markers"], chosen, repeats=1)
    rows = {(r["method"], r["lights"]): r for r in csv.DictReader(open(path))}
    exact = float(rows["exact", "0"]["mae_shadow"])
    # The exact visibility is the most accurate; sampling converges towards it.
    assert exact < float(rows["sampled", "8"]["mae_shadow"]) < float(rows["sampled", "2"]["mae_shadow"])
    assert exact < 0.01
    assert (tmp_path / "chart_shadow_stage.png").stat().st_size > 10_000
    assert (tmp_path / "chart_full_run.png").is_file()


def test_bench_cli_rejects_unknown_scenes(tmp_path, capsys):
    assert main(["bench", "--out", str(tmp_path), "--scenes", "nope", "--quick"]) == 2
    assert "unknown scene 'nope'" in capsys.readouterr().err


def test_tiny_auto_bench_runs_the_pipeline_and_scores_it(tmp_path):
    path = run_auto_bench(tmp_path, ["box_markers"], auto_combos(["opencv_sift"], ["fast"]), repeats=1)
    (row,) = list(csv.DictReader(open(path)))
    assert (row["backend"], row["preset"], row["status"], row["message"]) == ("opencv_sift", "fast", "ok", "")
    assert float(row["iou_shadow"]) > 0.85
    assert float(row["mae_shadow"]) < 0.2
    # The report's stages in line add up to most of the wall time; fast skips the refinement.
    stages = sum(float(row[f"{s}_s"]) for s in AUTO_STAGES)
    assert float(row["planes_s"]) > 0 and float(row["refine_s"]) == 0
    assert 0.5 * float(row["full_s"]) < stages <= float(row["full_s"])
    assert (tmp_path / "chart_auto_pipeline.png").stat().st_size > 10_000
    assert "| opencv_sift | fast |" in auto_table([row]) and "0 of 1" in auto_table([row])


def test_auto_bench_records_a_failed_run_as_a_row(tmp_path):
    # The curved scene has no face corners: the run stops at the epipole.
    path = run_auto_bench(tmp_path, ["curved"], auto_combos(["opencv_sift"], ["fast"]), repeats=1, charts=False)
    (row,) = list(csv.DictReader(open(path)))
    assert row["status"] == "failed" and "epipole" in row["message"] and row["iou_shadow"] == ""
    summary = summarise_auto([row])[AutoCombo("opencv_sift", "fast")]
    assert summary.failed == ("curved",) and not summary.any_ok
    write_auto_chart([row], tmp_path)  # nothing to plot still draws the chart, with the failure noted
    assert (tmp_path / "chart_auto_pipeline.png").is_file()


@pytest.mark.parametrize("option, bad, valid", [("--backends", "opencv_sift,nope", "opencv_orb"),
                                                ("--presets", "quick", "balanced")])
def test_bench_cli_rejects_unknown_backends_and_presets(tmp_path, capsys, option, bad, valid):
    assert main(["bench", "--out", str(tmp_path), "--quick", option, bad]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"unknown {option[2:-1]} '{bad.split(',')[-1]}'" in err and valid in err
    assert not any(tmp_path.iterdir())  # rejected before anything ran


def test_auto_bench_records_any_exception_of_a_run_as_a_failed_row(tmp_path, monkeypatch):
    def degenerate(*args, **kwargs):
        raise GeometryError("the detected base points are collinear")

    monkeypatch.setattr(bench, "run_and_save", degenerate)
    path = run_auto_bench(tmp_path, ["box_markers"], auto_combos(["opencv_orb"], ["balanced"]), repeats=2, charts=False)
    (row,) = list(csv.DictReader(open(path)))
    assert (row["status"], row["message"]) == ("failed", "GeometryError: the detected base points are collinear")
