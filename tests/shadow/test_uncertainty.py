"""The bootstrap that warns when the shadow is unstable under the points' own noise."""

from dataclasses import replace

import numpy as np
import pytest

from pipeline import synthetic as syn
from pipeline.stability import add_noise
from shadow.refine import refine_correspondences
from shadow.scene import residual_noise_px, solve_view
from shadow.uncertainty import SPREAD_WARNING, Spread, noise_estimate_px, refined_noise_px, scaled, shadow_spread, spread_warnings

SIZE = (320, 240)
SHAPE = (SIZE[1], SIZE[0])


def _noisy(seed: int, sigma: float, n_points: int):
    scene = syn.make_scene("box", seed, SIZE)
    clean = syn.correspondences(scene, np.random.default_rng(seed), 0.0, n_points)
    return add_noise(clean, np.random.default_rng(seed + 100), sigma)


@pytest.mark.parametrize("sigma", [0.5, 2.0])
def test_residual_noise_recovers_the_point_noise(sigma):
    corr = _noisy(0, sigma, 100)
    geom = solve_view(corr, 1.0)
    estimate, dof = residual_noise_px(geom.plane_residuals_px, geom.epipole.residuals_px)
    assert dof > 150
    assert estimate == pytest.approx(sigma, rel=0.2)


def test_few_residuals_barely_move_the_stated_noise():
    corr = _noisy(0, 0.0, 5)
    geom = solve_view(corr, 1.0)
    _, dof = residual_noise_px(geom.plane_residuals_px, geom.epipole.residuals_px)
    # Exact data: the estimate is the prior shrunk by the data's few degrees of freedom.
    assert noise_estimate_px(geom, 1.0) == pytest.approx(np.sqrt(2 / (dof + 2)), rel=1e-6)


def test_one_mismatch_does_not_read_as_noise_after_the_refinement():
    corr = _noisy(0, 0.5, 20)
    ground = corr.planes[0]
    moved = ground.points_b.copy()
    moved[3] += 50.0
    bad = replace(corr, planes=(replace(ground, points_b=moved),))
    clean = refined_noise_px(refine_correspondences(corr, 0.5), corr, 0.5)
    mismatched = refined_noise_px(refine_correspondences(bad, 0.5), bad, 0.5)
    assert clean == pytest.approx(0.5, rel=0.3)
    assert mismatched < 1.3 * clean
    # The plain fit's residuals, by contrast, are dragged by it everywhere.
    assert residual_noise_px(solve_view(bad, 1.0).plane_residuals_px)[0] > 4 * clean


def test_a_large_photo_is_judged_at_its_own_scale():
    """Shrinking to the bootstrap's 320 px must not make solvable data degenerate (the
    geometry's tolerances are in the run's pixels)."""
    from pipeline.stability import AXES

    case = AXES["collinear"].build(0.004, 0)
    big = scaled(case.corr, 4.0)
    geom = solve_view(big, 1.0)
    spread = shadow_spread(big, geom, 1.0, 1.0, (960, 1280), draws=4)
    assert spread.failed < 1.0


def test_well_spread_points_give_a_stable_shadow_and_no_warning():
    corr = _noisy(1, 0.3, 20)
    spread = shadow_spread(corr, solve_view(corr, 1.0), 1.0, 0.3, SHAPE, draws=6)
    # Far inside the limit after half the draws: the check stops there.
    assert spread.failed == 0 and spread.draws == 3
    assert 0 < spread.predicted_mae < SPREAD_WARNING / 3
    assert spread_warnings(spread) == []


def test_the_spread_grows_with_the_noise():
    low, high = (_noisy(1, s, 8) for s in (0.3, 3.0))
    s_low = shadow_spread(low, solve_view(low, 1.0), 1.0, 0.3, SHAPE, draws=6)
    s_high = shadow_spread(high, solve_view(high, 1.0), 1.0, 0.3, SHAPE, draws=6)
    assert s_high.noise_px > 3 * s_low.noise_px
    assert s_high.predicted_mae > 2 * s_low.predicted_mae
    if s_high.predicted_mae > SPREAD_WARNING / 3:
        assert s_high.draws == 6  # not far inside the limit: every draw is made


def test_warnings_name_the_instability():
    assert "shadow unstable" in spread_warnings(Spread(0.4, 1.0, 0.0, 8))[0]
    assert "geometry unstable" in spread_warnings(Spread(0.1, 1.0, 0.5, 8))[0]
    assert "geometry unstable" in spread_warnings(Spread(float("inf"), 1.0, 1.0, 8))[0]


def test_area_resize_is_the_mean_over_each_target_pixels_sources():
    from shadow.uncertainty import _area_resize

    image = np.random.default_rng(2).random((60, 90)).astype(np.float32)
    blocks = image.reshape(20, 3, 30, 3).mean(axis=(1, 3))
    assert np.allclose(_area_resize(image, (20, 30)), blocks, atol=1e-6)
    uneven = _area_resize(image, (7, 11))  # 60 / 7 and 90 / 11 rows and columns: uneven blocks
    rows, cols = (np.arange(60) * 7) // 60, (np.arange(90) * 11) // 90
    assert np.isclose(uneven[3, 5], image[rows == 3][:, cols == 5].mean(), atol=1e-6)
