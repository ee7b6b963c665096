"""The automatic-run benches (bench/auto_*.py) on the smallest inputs that exercise them."""

import numpy as np
import pytest

from pipeline.scenes import load_scene
from tests.conftest import script_module


def _load(name):
    return script_module(f"bench/{name}.py")


@pytest.fixture(scope="module")
def degradation():
    return _load("auto_degradation")


def test_degradations_keep_the_image_format_and_grow_with_the_level(degradation):
    img = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    for kind, levels in degradation.LEVELS.items():
        errs = []
        for level in levels:
            out = degradation.degrade(img, degradation.KINDS[kind], level, seed=1)
            assert out.shape == img.shape and out.dtype == np.uint8
            errs.append(np.abs(out.astype(float) - img).mean())
        # ordered from mild to strong (JPEG quality falls as the damage grows)
        assert errs == sorted(errs), (kind, errs)
    assert np.array_equal(degradation.degrade(img, "blur", 0.0, 0), img)
    assert np.array_equal(degradation.degrade(img, "noise", 0.0, 0), img)


def test_epipole_error_is_zero_for_the_true_epipole_and_90_for_a_turned_one():
    auto_run = _load("auto_run")
    sc = load_scene("box_markers")
    truth = np.append(sc.cameras["b"].project(sc.cameras["a"].centre[None])[0], 1.0)
    assert auto_run._epipole_error_deg({"epipole_b": list(truth / np.linalg.norm(truth))}, sc) < 1e-6
    c = np.array([sc.width / 2, sc.height / 2, 1.0])
    d = truth[:2] / truth[2] - c[:2]
    turned = np.array([c[0] - d[1], c[1] + d[0], 1.0])
    assert abs(auto_run._epipole_error_deg({"epipole_b": list(turned)}, sc) - 90.0) < 1e-6
    assert np.isnan(auto_run._epipole_error_deg({}, sc))


def test_degradation_run_one_reports_a_failure_line(tmp_path, degradation):
    """Blur of 6 px: no plane is found, and the row carries the failure, not a score (at 3 px the
    default contrast threshold of 0.01 still finds the ground)."""
    row = degradation.run_one(load_scene("box_markers"), "blur_sigma_px", 6.0, tmp_path)
    assert row["status"] == "failed" and "no receiving plane" in row["message"]


def test_disparity_visibility_shades_the_background_beside_a_nearer_block():
    """bench/middlebury.py's truth: a block of disparity 10 on a background of 2. Lights along the
    baseline (mu in [0, 1]) see the background right of the block's left edge... hidden from
    mu d_block - mu d_bg = 8 mu columns to the block's left, so the background pixel k columns left
    of the block is lit for mu < k / 8 (to a pixel), and the block itself and far pixels are always lit."""
    mb = _load("middlebury")
    disp = np.full((3, 40), 2.0)
    disp[:, 20:30] = 10.0
    vis = mb.disparity_visibility(disp, lights=81)
    assert np.allclose(vis[:, 20:30], 1.0) and np.allclose(vis[:, :10], 1.0) and np.allclose(vis[:, 30:], 1.0)
    for k in (2, 4, 6):   # the z-buffer's columns are whole pixels: one pixel of parallax in 8
        assert abs(vis[1, 20 - k] - k / 8) < 1 / 8, (k, vis[1, 20 - k])
    assert vis[1, 19] < vis[1, 17] < vis[1, 13]


def test_whatif_lookups_give_the_real_results_and_count_misses():
    """bench/auto_whatif.py makes a step free by looking its result up: a grabCut lookup writes
    the real call's mask and models into the caller's arrays; a function lookup returns a copy
    of the real result; keys are the inputs' bytes, and every first call counts as a miss."""
    import cv2

    whatif = _load("auto_whatif")
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    img[10:30, 15:35] = (200, 40, 40)
    mask = np.full((40, 50), cv2.GC_PR_BGD, np.uint8)
    mask[12:28, 17:33], mask[:3] = cv2.GC_FGD, cv2.GC_BGD

    def call(grabcut):
        m, b, f = mask.copy(), np.zeros((1, 65)), np.zeros((1, 65))
        cv2.setRNGSeed(0)
        grabcut(img, m, None, b, f, 2, cv2.GC_INIT_WITH_MASK)
        return m, b, f

    free = whatif.free_grabcut(cv2.grabCut)
    whatif.MISSES["count"] = 0
    real, first, looked_up = call(cv2.grabCut), call(free), call(free)
    assert all(np.array_equal(x, y) for x, y in zip(real, first)) and all(np.array_equal(x, y) for x, y in zip(real, looked_up))
    assert whatif.MISSES["count"] == 1
    sums = whatif.free_function(lambda a, scale=1: {"total": a.sum() * scale})
    assert sums(np.ones(3)) == {"total": 3.0} and sums(np.ones(3), scale=2) == {"total": 6.0}
    assert sums(np.ones(3))["total"] == 3.0 and whatif.MISSES["count"] == 3
    assert whatif.digest(np.zeros(2), (np.ones(2),)) != whatif.digest(np.zeros(2), (np.zeros(2),))


def test_tradeoff_target_use_is_one_at_the_targets_and_the_csv_round_trips(tmp_path):
    """bench/auto_tradeoff.py: a view at exactly a target uses 1 of it, the worse of IoU and MAE
    counts, a failed scene is infinite; every config resolves, and the rows it writes read back
    and chart."""
    import math

    tradeoff = _load("auto_tradeoff")
    at = {"iou_a": 0.9, "iou_b": 0.95, "mae_a": 0.025, "mae_b": 0.05}
    assert tradeoff.target_use(at, "box_markers") == pytest.approx(1.0)
    assert tradeoff.target_use({**at, "iou_b": 0.8}, "box_markers") == pytest.approx(2.0)
    no_markers = {"iou_a": 0.85, "iou_b": 0.9, "mae_a": 0.075, "mae_b": 0.05}  # its targets are 1.5x looser
    assert tradeoff.target_use(no_markers, "no_markers") == pytest.approx(1.0)
    assert tradeoff.target_use(no_markers, "box_markers") == pytest.approx(1.5)
    assert tradeoff.target_use({"failed": "no receiving plane"}, "slab") == math.inf
    assert set(tradeoff.TARGETS) == {"box_markers", "multi_objects", "no_markers", "room_corner", "slab", "unequal_heights"}
    checked = {name: tradeoff.checked(tradeoff.config_of(name)) for name in tradeoff.CONFIGS}
    assert checked["balanced"] and checked["accurate"] and not checked["fast"]
    rows = [{"config": "balanced", "preset": "balanced", "overrides": "", "checked": True, "ratio": 3.1, "ratio_q1": 3.0,
             "ratio_q3": 3.3, "run_s": 1.1, "baseline_s": 0.35, "target_use": 0.94, "worst": "slab", "failed": "",
             "mae_sum": 0.4},
            {"config": "fast", "preset": "fast", "overrides": "shadow.stability_draws=0", "checked": False,
             "ratio": 2.4, "ratio_q1": 2.3, "ratio_q3": 2.6, "run_s": 0.9, "baseline_s": 0.37, "target_use": math.inf,
             "worst": "room_corner", "failed": "room_corner", "mae_sum": 0.3}]
    import csv

    with open(tmp_path / "tradeoff.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=tradeoff.FIELDS)
        w.writeheader()
        w.writerows(rows)
    assert tradeoff.read_rows(tmp_path / "tradeoff.csv") == rows
    assert tradeoff.write_chart(rows, tmp_path / "t.png").stat().st_size > 10_000


def test_tradeoff_accuracy_names_the_worst_scene_and_speed_takes_each_runs_own_baseline(tmp_path, monkeypatch):
    """accuracy(): the worst scene's target use, failed scenes listed (and left out of the MAE
    sum); speed(): each run's ratio to the baseline timed just before it, medians and quartiles."""
    import math
    import types

    tradeoff = _load("auto_tradeoff")
    rows = {"slab": {"iou_a": 0.92, "iou_b": 0.94, "mae_a": 0.047, "mae_b": 0.039},
            "room_corner": {"failed": "no object could be modelled"}}
    good = {"iou_a": 0.99, "iou_b": 0.99, "mae_a": 0.01, "mae_b": 0.01}
    monkeypatch.setattr(tradeoff, "score", lambda scene, preset, out, overrides: {"scene": scene, **rows.get(scene, good)})
    acc = tradeoff.accuracy("balanced", tmp_path)
    assert acc["target_use"] == math.inf and acc["worst"] == "room_corner" and acc["failed"] == "room_corner"
    rows.pop("room_corner")
    acc = tradeoff.accuracy("balanced", tmp_path)
    assert acc["worst"] == "slab" and acc["target_use"] == pytest.approx(0.94) and acc["failed"] == ""
    assert acc["mae_sum"] == pytest.approx(0.047 + 0.039 + 5 * 0.02)  # slab and five good scenes

    clock, last = [0.0], [0.0]
    bases = iter([0.5, 0.25] * 3)  # the machine doubles its speed between every two configs' runs
    monkeypatch.setattr(tradeoff, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))

    def base(*_):
        last[0] = next(bases)
        clock[0] += last[0]

    def run():
        clock[0] += 3.0 * last[0]  # 3x the baseline that ran just before it

    monkeypatch.setattr(tradeoff, "baseline", base)
    monkeypatch.setattr(tradeoff, "run_and_save", lambda a, b, out, config: run() if out.name != "warm" else None)
    monkeypatch.setattr(tradeoff, "import_for", lambda c: None)
    got = tradeoff.speed(["balanced", "fast"], 3, tmp_path)
    for name in ("balanced", "fast"):
        assert got[name]["ratio"] == pytest.approx(3.0)
        assert got[name]["ratio_q1"] == pytest.approx(3.0) and got[name]["ratio_q3"] == pytest.approx(3.0)
    assert got["balanced"]["baseline_s"] == pytest.approx(0.5) and got["fast"]["baseline_s"] == pytest.approx(0.25)


@pytest.fixture(scope="module")
def fuzz():
    return _load("auto_fuzz")


def test_fuzz_table_is_well_formed_and_quick_covers_every_step(fuzz):
    """bench/auto_fuzz.py: every case names a known source and known steps, names are unique and
    rebuilt from the specs, and QUICK (a subset) uses every op and every kind of source."""
    assert len(fuzz.CASES) == len(fuzz.ROWS) > 200
    for name, (source, steps) in fuzz.CASES.items():
        assert source in fuzz.SOURCES and fuzz.case_name(source, steps) == name
        for op, _ in steps:
            assert op in fuzz.PAIR_OPS or op.removesuffix("_a").removesuffix("_b") in fuzz.OPS, (name, op)
    assert set(fuzz.QUICK) <= set(fuzz.CASES) and fuzz.select_cases(quick=True) == [n for n in fuzz.CASES if n in fuzz.QUICK]
    used = {op.removesuffix("_a").removesuffix("_b") for n in fuzz.QUICK for op, _ in fuzz.CASES[n][1]}
    assert used == set(fuzz.OPS) | set(fuzz.PAIR_OPS)
    kinds = {fuzz.CASES[n][0].split("_")[0] for n in fuzz.QUICK}
    assert {"box", "mb", "moto", "sk", "flat"} <= kinds
    assert fuzz.select_cases(patterns=["box_markers_x0.2*"]) == ["box_markers_x0.2", "box_markers_x0.25"]


def test_fuzz_cases_build_valid_deterministic_pairs(fuzz, tmp_path):
    """A few cases written and read back as the CLI reads them: the shapes and pixel formats the
    steps promise, the same pixels from the same name, and B changed only where a step says so."""
    import cv2

    from pipeline.imageio import read_image

    a0, b0 = fuzz.source_pair("box_markers")
    expect = {"box_markers_x0.5": ((240, 320, 3), (240, 320, 3), np.uint8),
              "box_markers_16bit": ((480, 640, 3), (480, 640, 3), np.uint16),
              "box_markers_bgra": ((480, 640, 4), (480, 640, 4), np.uint8),
              "box_markers_gray": ((480, 640), (480, 640), np.uint8),
              "box_markers_rot90": ((640, 480, 3), (640, 480, 3), np.uint8),
              "box_markers_x0.9_b": ((480, 640, 3), (432, 576, 3), np.uint8),
              "box_markers_x0.025_crop_tl16": ((12, 16, 3), (12, 16, 3), np.uint8),
              "box_markers_noise12": ((480, 640, 3), (480, 640, 3), np.uint8),
              "box_markers_gain1.4_b": ((480, 640, 3), (480, 640, 3), np.uint8),
              "box_markers_swap": ((480, 640, 3), (480, 640, 3), np.uint8),
              "box_markers_planewarp": ((480, 640, 3), (480, 640, 3), np.uint8),
              "blank_crop_px1": ((1, 1, 3), (1, 1, 3), np.uint8)}
    for name, (shape_a, shape_b, dtype) in expect.items():
        pa, pb = fuzz.write_case(name, tmp_path / name)
        if name == "blank_crop_px1":   # too small for read_image, which is the point of the case
            a, b = (cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in (pa, pb))
        else:
            a, b = read_image(pa), read_image(pb)
        assert (a.shape, b.shape, a.dtype, b.dtype) == (shape_a, shape_b, dtype, dtype), name
    again = fuzz.build_pair(*fuzz.CASES["box_markers_noise12"], fuzz.case_seed("box_markers_noise12"))
    assert np.array_equal(read_image(tmp_path / "box_markers_noise12" / "b.png"), again[1])
    assert np.abs(again[0].astype(float) - a0).mean() > 5   # noisy, and the source left alone
    assert np.array_equal(fuzz.source_pair("box_markers")[0], a0)
    gained = read_image(tmp_path / "box_markers_gain1.4_b" / "a.png"), read_image(tmp_path / "box_markers_gain1.4_b" / "b.png")
    assert np.array_equal(gained[0], a0) and gained[1].mean() > 1.2 * b0.mean()
    swapped = read_image(tmp_path / "box_markers_swap" / "a.png")
    assert np.array_equal(swapped, b0)


def test_fuzz_classify_follows_the_cli_contract(fuzz):
    """Exit 2/4 with one error line is a clean failure, more lines or a traceback or exit 3 a bug;
    exit 0 with no shadow in either view is silent-empty; None is a timeout; warnings never count."""
    warn = "shadowpair: warning: epipole: few corners\n"
    err = "shadowpair: error: no receiving plane: 0 markers in A, 0 in B (diagnostics in x/report.json)\n"
    shadow = {"views": {"a": {"shadow_pixels": 10}, "b": {"shadow_pixels": 0}}, "warnings": []}
    empty = {"views": {"a": {"shadow_pixels": 0}, "b": {"shadow_pixels": 0}}, "warnings": ["w"]}
    classify = fuzz.classify
    assert classify(0, warn, shadow) == ("ok", "shadow pixels 10 / 0")
    assert classify(0, "", empty)[0] == "silent_empty"
    assert classify(0, "", None)[0] == "internal" and classify(0, "", {"views": {}})[0] == "internal"
    assert classify(4, warn + err, None) == ("failed", err.strip())
    assert classify(2, "shadowpair: error: image 'a.png' is 1x1\n", None)[0] == "failed"
    assert classify(4, err + err, None)[0] == "internal"
    assert classify(4, "", None)[0] == "internal"
    assert classify(3, "shadowpair: internal error: ValueError: boom (set SHADOWPAIR_DEBUG=1)\n", None) == \
        ("internal", "shadowpair: internal error: ValueError: boom (set SHADOWPAIR_DEBUG=1)")
    tb = 'Traceback (most recent call last):\n  File "x.py", line 1, in <module>\nIndexError: index 0 is out of bounds\n'
    assert classify(1, tb, None) == ("internal", "exit 1, traceback: IndexError: index 0 is out of bounds")
    assert classify(0, tb, shadow)[0] == "internal"
    assert classify(-9, "", None)[0] == "internal"
    assert classify(None, "", None)[0] == "timeout"
    rows = [{"case": "c1", "outcome": "ok", "message": ""}, {"case": "c2", "outcome": "internal", "message": "boom"}]
    table = fuzz.summarize(rows)
    assert "| ok | 1 |" in table and "| internal | 1 |" in table and "- c2 (internal): boom" in table


def test_auto_scaling_builds_its_cases(tmp_path):
    import cv2

    scaling = _load("auto_scaling")
    a, b = scaling.case_pair("320x240", tmp_path)
    assert cv2.imread(str(a)).shape == (240, 320, 3) and cv2.imread(str(b)).shape == (240, 320, 3)
    assert scaling.case_pair("playtable_q", tmp_path)[0].name == "a.png"
    with pytest.raises(SystemExit, match="unknown case"):
        scaling.case_pair("huge", tmp_path)


def test_real_figure_panels_tint_the_shadow_only_and_stack_into_rows():
    fig = _load("real_figure")
    image = np.full((40, 60, 3), 200, np.uint8)
    vis = np.ones((40, 60), np.float32)
    vis[10:20, 10:30] = 0.0
    vis[30:, :] = np.nan  # no floor known there: lit
    panel = fig._panel(image, vis, "x")
    assert panel.shape[0] == fig.ROW_HEIGHT
    s = fig.ROW_HEIGHT / 40
    shadow, lit = panel[int(15 * s), int(20 * s)], panel[int(35 * s), int(50 * s)]
    assert shadow[1] < 100 and shadow[0] > 200  # magenta: green gone, blue and red up
    assert (lit == 200).all()
    rows = fig._montage([[panel, panel], [panel]])
    assert rows.shape == (2 * (fig.ROW_HEIGHT + 4), 2 * panel.shape[1], 3)
