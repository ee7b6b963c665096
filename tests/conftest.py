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


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
