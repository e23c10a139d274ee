"""Shared fixtures: exact workpieces and their clouds (cached per session)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from freeseg_cad.workpieces import sample_points, workpiece


@functools.cache
def _cloud(name: str, size: float, pitch: float, noise: float, seed: int, scattered: bool) -> np.ndarray:
    return sample_points(
        workpiece(name, size), pitch_mm=pitch, noise_mm=noise, seed=seed, scattered=scattered
    )


@pytest.fixture(scope="session")
def cloud_of():
    """``cloud_of(name, size=100, pitch=1, noise=0.0035, seed=1, scattered=False)`` -> (n, 3)."""

    def make(name, size=100.0, pitch=1.0, noise=0.0035, seed=1, scattered=False):
        return _cloud(name, float(size), float(pitch), float(noise), int(seed), bool(scattered)).copy()

    return make
