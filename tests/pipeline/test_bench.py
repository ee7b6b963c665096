import csv

from pipeline.bench import Variant, pareto_front, run_bench
from pipeline.cli import main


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
