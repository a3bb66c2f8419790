"""Friction law: Coulomb offset + viscous slope, tanh-smoothed around zero speed."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from machine_models.friction import coulomb_friction_force


def test_zero_at_rest_and_odd_in_speed():
    speeds = jnp.linspace(-0.2, 0.2, 41)
    assert float(coulomb_friction_force(2.0, 3.0, 0.0)) == 0.0
    np.testing.assert_allclose(coulomb_friction_force(2.0, 3.0, speeds),
                               -coulomb_friction_force(2.0, 3.0, -speeds), atol=1e-6)


def test_outside_the_band_it_is_offset_plus_slope_times_speed():
    assert float(coulomb_friction_force(2.0, 3.0, 0.1)) == pytest.approx(2.0 + 0.3, rel=1e-6)
    assert float(coulomb_friction_force(2.0, 3.0, -0.1)) == pytest.approx(-2.3, rel=1e-6)


def test_slope_at_rest_is_finite_offset_over_band_plus_viscous():
    slope = jax.grad(lambda v: coulomb_friction_force(2.0, 3.0, v, 0.01))(0.0)
    assert float(slope) == pytest.approx(2.0 / 0.01 + 3.0)
