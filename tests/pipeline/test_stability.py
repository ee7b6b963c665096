"""The stability study: its bookkeeping, a tiny real run, and that each detected failure warns."""

import csv

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import apply_overrides, resolve
from pipeline.run import solve_pair
from pipeline.stability import AXES, BREAK_MAE, DetectionFailed, add_noise, breakdowns, run_study
from shadow.scene import GeometryError


def _row(level, mae, warned, method="exact", status="ok"):
    return {"axis": "noise", "level": level, "measured": level, "method": method, "status": status,
            "mae_shadow": mae, "warned": warned}


def test_breakdown_is_the_first_level_whose_median_passes_the_limit():
    rows = [_row(0.5, 0.01, False), _row(0.5, 0.02, False), _row(1, 0.30, True), _row(1, 0.10, False),
            _row(1, 0.40, False), _row(2, 0.5, True), _row(2, 0.0, True, status="error")]
    (b,) = breakdowns(rows)
    assert b["breakdown"] == 1 and b["breakdown_x"] == "1"
    # Broken draws: 0.30 (warned), 0.40 (silent), 0.5 (warned), the error (counts 1.0, warned).
    assert (b["broken_draws"], b["silent"]) == (4, 1)
    # Unbroken: 0.01, 0.02, 0.10, none warned.
    assert (b["unbroken_draws"], b["false_alarms"]) == (3, 0)


def test_most_draws_failing_is_a_breakdown_even_when_the_rest_are_good():
    rows = [_row(1, 0.01, False), _row(1, float("nan"), True, status="error"), _row(1, float("nan"), True, status="error")]
    assert breakdowns(rows)[0]["breakdown"] == 1


def test_a_tiny_study_runs_every_method_and_writes_its_outputs(tmp_path):
    rows_path, table_path, chart = run_study(tmp_path, ["collinear"], quick=True)
    rows = list(csv.DictReader(open(rows_path)))
    assert {r["method"] for r in rows} == {"paper", "sampled", "exact", "exact+refine"}
    mild = [r for r in rows if float(r["level"]) == AXES["collinear"].levels[0]]
    assert all(r["status"] == "ok" for r in mild)
    assert min(float(r["mae_shadow"]) for r in mild) < BREAK_MAE
    table = {r["method"]: r for r in csv.DictReader(open(table_path))}
    # Reference points on one line (0.1 px across it) leave no homography: every method
    # breaks at the harshest level, and says so.
    assert all(r["breakdown"] != "" and r["silent"] == "0" for r in table.values())
    assert chart.stat().st_size > 20_000


def test_stability_cli_rejects_an_unknown_axis(tmp_path, capsys):
    assert main(["stability", "--out", str(tmp_path), "--axes", "nope"]) == 2
    assert "unknown axis 'nope'" in capsys.readouterr().err


# Each axis at its harshest level, where the study finds the methods broken: the run
# must say so, with the warning (or error) that names the cause.
FAILURES = [
    ("noise", 8.0, 1, "exact", "parallax lines miss the epipole"),
    ("noise", 8.0, 1, "exact+refine", "data cannot be made consistent"),
    ("points", 4, 0, "exact", "shadow unstable"),
    ("points", 4, 0, "paper", "the paper's method needs 5 reference points"),
    ("collinear", 0.0015, 0, "exact+refine", "GeometryError: plane 'ground': source points are degenerate"),
    ("close_pair", 0.003, 1, "exact", "shadow unstable"),
    ("close_pair", 0.003, 1, "paper", "the paper's method skipped it"),
    ("baseline", 0.5, 1, "exact+refine", "shadow unstable"),
    ("baseline", 0.5, 1, "paper", "the paper's five reference points transfer the vertices"),
]


@pytest.mark.parametrize("axis, level, seed, method, expected", FAILURES)
def test_each_breakdown_is_reported(axis, level, seed, method, expected):
    from pipeline.stability import METHODS

    case = AXES[axis].build(level, seed)
    sigma = level if AXES[axis].sigma < 0 else AXES[axis].sigma
    noisy = add_noise(case.corr, np.random.default_rng([seed, 0, 7]), sigma)
    config = apply_overrides(resolve(), METHODS[method])
    try:
        said = " | ".join(solve_pair(noisy, case.shapes, config, case.intrinsics).warnings)
    except GeometryError as exc:
        said = f"GeometryError: {exc}"
    assert expected in said


def test_a_photo_blurred_past_the_face_corners_stops_with_a_reason():
    """6 px of blur (at 3 px the default contrast threshold, 0.01, still finds the ground)."""
    with pytest.raises(DetectionFailed, match="no receiving plane: .* needs 30"):
        AXES["blur"].build(6.0, 0)


def test_bench_can_regenerate_the_stability_chart_too(tmp_path, monkeypatch, capsys):
    """``shadowpair bench --stability DIR``: one command for every chart; the study itself
    is tested above, so its run is recorded here, not repeated."""
    import pipeline.stability as stability

    calls = []

    def fake_study(out, axes, seeds, draws, quick, progress=None):
        calls.append((out, tuple(axes), seeds, draws, quick))
        table = tmp_path / "breakdown.csv"
        table.write_text("axis,method,breakdown,breakdown_x,broken_draws,silent,unbroken_draws,false_alarms\n"
                         "noise,exact,4.0,4,1,0,1,0\n")
        return tmp_path / "stability.csv", table, tmp_path / "stability.png"

    monkeypatch.setattr(stability, "run_study", fake_study)
    assert main(["bench", "--no-oracle", "--no-auto", "--stability", str(tmp_path / "st"), "--quick"]) == 0
    assert calls == [(str(tmp_path / "st"), tuple(AXES), 3, 2, True)]
    assert "| noise | exact | 4.0; 4 |" in capsys.readouterr().out
