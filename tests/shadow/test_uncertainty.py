"""The bootstrap that warns when the shadow is unstable under the points' own noise."""

import numpy as np
import pytest

from pipeline import synthetic as syn
from pipeline.stability import add_noise
from shadow.scene import residual_noise_px, solve_view
from shadow.uncertainty import SPREAD_WARNING, Spread, noise_estimate_px, shadow_spread, spread_warnings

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
    assert noise_estimate_px(geom, corr, 1.0) == pytest.approx(np.sqrt(2 / (dof + 2)), rel=1e-6)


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
