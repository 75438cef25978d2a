"""Cube comparison, eq. 21."""
import math

import numpy as np
import pytest

from analysis.cube import (
    cube_diagonal_m, cube_impulse_per_distance_Ns, cube_takeoff_velocity, fit_epsilon,
)


def test_eq21_numbers():
    l = cube_diagonal_m(0.2, 0.1)
    assert l == pytest.approx(0.2)
    # g (m l^2 + I_S) / (2 l u sin(pi/4)) with m = 1.405 kg, I_S = 3e-3 kg m^2, u = 1 m/s
    base = 9.81 * (1.405 * 0.04 + 3e-3) / (2 * 0.2 * 1.0 * math.sin(math.pi / 4))
    assert base == pytest.approx(2.0533, abs=1e-4)
    assert cube_impulse_per_distance_Ns(1.0) == pytest.approx(base, rel=1e-12)
    assert cube_impulse_per_distance_Ns(0.5, 0.87) == pytest.approx(2 * 0.13 * base, rel=1e-12)
    assert cube_impulse_per_distance_Ns(1.0, 1.0) == 0.0


def test_eq20_direction_is_perpendicular_to_the_diagonal():
    vx, vy, w = cube_takeoff_velocity(0.3)
    assert vx == pytest.approx(vy)  # alpha = pi/4
    assert w < 0.0


def test_fit_epsilon_recovers_restitution():
    u = np.linspace(0.05, 0.6, 12)
    y = cube_impulse_per_distance_Ns(u, 0.87) * np.exp(np.random.default_rng(1).normal(0, 0.01, u.size))
    assert fit_epsilon(u, y) == pytest.approx(0.87, abs=0.01)
    assert fit_epsilon(u, cube_impulse_per_distance_Ns(u, 0.3)) == pytest.approx(0.3, abs=1e-9)


def test_cube_input_errors():
    with pytest.raises(ValueError, match="speed"):
        cube_impulse_per_distance_Ns(0.0)
    with pytest.raises(ValueError, match="epsilon"):
        cube_impulse_per_distance_Ns(1.0, 1.5)
    with pytest.raises(ValueError, match="fit_epsilon"):
        fit_epsilon([0.0], [1.0])
