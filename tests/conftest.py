"""Shared fixtures: physical synthetic scenes and their 3D truth, built once per session."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pipeline import synthetic as syn

SIZE = (200, 150)


@functools.lru_cache(maxsize=None)
def scene(kind: str, seed: int = 1) -> syn.Scene3D:
    return syn.make_scene(kind, seed=seed, size=SIZE)


@functools.lru_cache(maxsize=None)
def truth(kind: str, view: int, seed: int = 1, mu_range=(0.0, 1.0)) -> np.ndarray:
    return syn.truth_visibility(scene(kind, seed), view, mu_range)


def view_inputs(kind: str, view: int, seed: int = 1, noise_px: float = 0.0):
    """(geometry, correspondences, lifted objects) of one view, from exact (or noisy) 2D data."""
    return syn.view_inputs(scene(kind, seed), view, np.random.default_rng(seed), noise_px)


def collinear_points_and_homography(seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Four well-separated collinear points and a strongly projective homography that keeps
    them on one side of its line at infinity, or None for a draw that does not qualify."""
    rng = np.random.default_rng(seed)
    p, q = rng.uniform(0, 500, 2), rng.uniform(0, 500, 2)
    ts = np.sort(rng.uniform(-0.5, 1.5, 4))
    if np.min(np.diff(ts)) < 0.05 or np.linalg.norm(q - p) < 50:
        return None
    pts = p + ts[:, None] * (q - p)
    H = np.eye(3) + rng.normal(0, 0.5, (3, 3))
    H[2, :2] = rng.normal(0, 2e-3, 2)
    w = (np.c_[pts, np.ones(4)] @ H.T)[:, 2]
    if np.any(np.abs(w) < 0.2) or np.any(np.sign(w) != np.sign(w[0])):
        return None
    return pts, H


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
