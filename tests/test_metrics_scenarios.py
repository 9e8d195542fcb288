"""Metrics on hand-made signals with known answers; signals and samplers."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot import metrics
from jaxrobot.scenarios import (
    SamplerConfig, harmonic_disturbance, mapped_reference, sample_perturbations, sinusoid_reference,
)

T = jnp.linspace(0.0, 4.0, 4001)  # 1 ms grid


def test_stable_max_and_rms():
    e = jnp.stack([jnp.where(T < 2.0, 1.0, 0.01 * jnp.sin(2 * np.pi * T)), 0.5 * jnp.ones_like(T)], axis=1)
    np.testing.assert_allclose(metrics.stable_max_error(T, e), [0.01, 0.5], rtol=1e-6)
    np.testing.assert_allclose(metrics.rms_error(e)[1], 0.5, rtol=1e-12)
    sine = jnp.sin(2 * np.pi * T)[:, None]
    np.testing.assert_allclose(metrics.rms_error(sine[:-1]), [np.sqrt(0.5)], rtol=1e-3)


def test_convergence_time():
    e = jnp.exp(-5.0 * T)[:, None]  # crosses 1e-4 at ln(1e4)/5
    np.testing.assert_allclose(metrics.convergence_time(T, e, 1e-4), np.log(1e4) / 5, atol=1.5e-3)
    assert float(metrics.convergence_time(T, 1e-6 * jnp.ones((T.size, 1)), 1e-4)) == 0.0
    assert np.isinf(float(metrics.convergence_time(T, jnp.ones((T.size, 1)), 1e-4)))
    # A late excursion resets the settling time.
    e2 = e.at[3000, 0].set(1.0)
    np.testing.assert_allclose(metrics.convergence_time(T, e2, 1e-4), T[3001])


def test_chattering_measures():
    A, f = 2.0, 3.0
    smooth = A * jnp.sin(2 * np.pi * f * T)[:, None]
    np.testing.assert_allclose(metrics.total_variation_rate(T, smooth), [4 * A * f], rtol=2e-3)
    assert float(metrics.high_frequency_fraction(T, smooth, 20.0)) < 1e-3
    switching = jnp.where(jnp.arange(T.size) % 2 == 0, 1.0, -1.0)[:, None]
    assert float(metrics.high_frequency_fraction(T, switching, 20.0)) > 0.99
    np.testing.assert_allclose(metrics.total_variation_rate(T, switching), [2.0 / 1e-3], rtol=2e-3)


def test_phase_effort_estimate_ise():
    s = jnp.stack([jnp.where(T < 2, 3.0, -0.02), jnp.zeros_like(T)], axis=1)
    np.testing.assert_allclose(metrics.phase_neighbourhood(T, s), 0.02)
    u = jnp.stack([jnp.linspace(-5, 2, T.size), 3 * jnp.ones_like(T)], axis=1)
    np.testing.assert_allclose(metrics.peak(u), [5.0, 3.0])
    np.testing.assert_allclose(metrics.rms(u)[1], 3.0)
    est = jnp.zeros((T.size, 2)).at[:, 0].set(3.0).at[:, 1].set(4.0)
    np.testing.assert_allclose(metrics.estimate_error(est, jnp.zeros_like(est)), 5.0)
    np.testing.assert_allclose(metrics.integral_squared_error(T, jnp.ones((T.size, 1))), 4.001, rtol=1e-12)


def test_sinusoid_reference_derivatives_and_harmonic_disturbance():
    ref = sinusoid_reference([0.5, 0.0, 0.0], [0.04, 0.15, 0.15], np.pi, [0.0, 0.0, np.pi / 2])
    t = jnp.asarray(0.3)
    r = ref(t)
    np.testing.assert_allclose(r.y, [0.5 + 0.04 * np.sin(0.3 * np.pi), 0.15 * np.sin(0.3 * np.pi), 0.15 * np.cos(0.3 * np.pi)])
    np.testing.assert_allclose(r.yd, jax.jacfwd(lambda s: ref(s).y)(t), rtol=1e-12)
    np.testing.assert_allclose(r.ydd, jax.jacfwd(lambda s: ref(s).yd)(t), rtol=1e-12)
    d = harmonic_disturbance([2.0, 0.1, 0.1], 2 * np.pi, [0.0, 1.0, np.pi / 2])
    np.testing.assert_allclose(d(t), [2 * np.sin(0.6 * np.pi), 0.1 * np.sin(0.6 * np.pi + 1), 0.1 * np.cos(0.6 * np.pi)], atol=1e-15)


def _square(params, p):
    return params * p**2


def test_mapped_reference_uses_chain_rule():
    inner = sinusoid_reference([1.0], [0.5], [2.0], [0.0])
    ref = mapped_reference(_square, jnp.asarray(3.0), inner)
    t = 0.7
    p, pd, pdd = 1 + 0.5 * np.sin(2 * t), np.cos(2 * t), -2 * np.sin(2 * t)
    r = ref(jnp.asarray(t))
    np.testing.assert_allclose(r.y, [3 * p**2], rtol=1e-12)
    np.testing.assert_allclose(r.yd, [6 * p * pd], rtol=1e-12)
    np.testing.assert_allclose(r.ydd, [6 * (pd**2 + p * pdd)], rtol=1e-12)


def test_sampler_is_keyed_and_in_range():
    cfg = SamplerConfig(mismatch=0.2, initial_error=0.01, harmonics=2)
    a = sample_perturbations(jax.random.PRNGKey(0), 1000, jnp.array([2.0, 0.1, 0.1]), cfg)
    b = sample_perturbations(jax.random.PRNGKey(0), 1000, jnp.array([2.0, 0.1, 0.1]), cfg)
    c = sample_perturbations(jax.random.PRNGKey(1), 1000, jnp.array([2.0, 0.1, 0.1]), cfg)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a.dist_phase, c.dist_phase)
    assert a.dist_amplitude.shape == (1000, 2, 3)
    assert 0.8 <= float(a.mass_scale.min()) and float(a.mass_scale.max()) <= 1.2
    assert float(jnp.abs(a.initial_error).max()) <= 0.01
    assert float(a.dist_amplitude[:, :, 0].max()) <= 2.0 + 1e-12  # 2 × nominal / K with K = 2
    with pytest.raises(ValueError, match="n_samples"):
        sample_perturbations(jax.random.PRNGKey(0), 0, jnp.ones(3))
