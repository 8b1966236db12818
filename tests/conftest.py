"""Shared fixtures: paths and a random-state generator for physics checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def thesis_path() -> Path:
    return SCENARIOS / "thesis.toml"


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States and controls spread over the thesis flight envelope (and somewhat beyond)."""
    x = np.column_stack([
        rng.uniform(25500.0, 45000.0, n),
        rng.uniform(-300.0, 300.0, (n, 2)), rng.uniform(0.0, 500.0, n),
        rng.uniform(-30.0, 30.0, (n, 3)),
        rng.uniform(-0.6, 0.6, (n, 3)),
        rng.uniform(-0.35, 0.35, (n, 3)),
    ])
    u = np.column_stack([
        rng.uniform(-3e5, 3e5, (n, 2)), rng.uniform(1e5, 1e6, n),
        rng.uniform(-1e4, 1e4, (n, 3)),
    ])
    return x, u
