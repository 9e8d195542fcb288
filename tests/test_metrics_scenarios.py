"""Metrics on hand-made signals with known answers; signals and samplers."""
from typing import NamedTuple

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


class _Ref(NamedTuple):
    y: jnp.ndarray


class _Traj(NamedTuple):
    """The fields of jaxrobot.sim.Trajectory that metrics.summarize reads."""

    t: jnp.ndarray
    y: jnp.ndarray
    ref: _Ref
    u: jnp.ndarray
    info: dict
    diverged: jnp.ndarray
    t_diverged: jnp.ndarray

    @property
    def error(self):
        return self.y - self.ref.y


def _random_traj(seed=0, N=400, n=3, m=2, with_s=True):
    r = np.random.default_rng(seed)
    t = np.arange(N) * 1e-3
    decay = np.exp(-30.0 * t)[:, None]
    e = decay * r.normal(size=(N, n)) * [1e-2, 1e-3, 3e-2] + 1e-5 * r.normal(size=(N, n))
    yd = r.normal(size=(N, n))
    u = np.cumsum(r.normal(size=(N, m)), axis=0) + 5.0 * np.sign(r.normal(size=(N, m)))
    info = {"s": r.normal(size=(N, n))} if with_s else {}
    return _Traj(jnp.asarray(t), jnp.asarray(yd + e), _Ref(jnp.asarray(yd)), jnp.asarray(u), info,
                 jnp.asarray(False), jnp.asarray(np.inf))


def test_summary_of_one_trajectory_against_numpy():
    tr = _random_traj()
    t, e, u, s = (np.asarray(a) for a in (tr.t, tr.error, tr.u, tr.info["s"]))
    S = t >= t[0] + 0.5 * (t[-1] - t[0])
    got = jax.jit(metrics.summarize, static_argnames=("bands", "hf_cutoff"))(tr, bands=(1e-3, 1e-4))
    np.testing.assert_allclose(got.stable_max_error, np.abs(e[S]).max(axis=0), rtol=1e-13)
    np.testing.assert_allclose(got.stable_rms_error, np.sqrt((e[S] ** 2).mean(axis=0)), rtol=1e-13)
    np.testing.assert_allclose(got.rms_error, np.sqrt((e ** 2).mean(axis=0)), rtol=1e-13)
    for k, band in enumerate((1e-3, 1e-4)):  # first t after the last sample with |e|∞ >= band
        last = np.flatnonzero(np.abs(e).max(axis=1) >= band)[-1]
        expected = np.inf if last == len(t) - 1 else t[last + 1]
        assert float(got.convergence_time[k]) == expected
    np.testing.assert_allclose(got.phase_neighbourhood, np.abs(s[S]).max(), rtol=1e-13)
    np.testing.assert_allclose(got.peak_effort, np.abs(u).max(axis=0), rtol=1e-13)
    np.testing.assert_allclose(got.rms_effort, np.sqrt((u ** 2).mean(axis=0)), rtol=1e-13)
    k = np.flatnonzero(S)
    tv = np.abs(np.diff(u[k], axis=0)).sum(axis=0) / (t[k[-1]] - t[k[0]])
    np.testing.assert_allclose(got.total_variation, tv, rtol=1e-12)
    # high-frequency fraction: periodogram of the differenced input over the last half
    du = np.diff(u[-len(t) // 2:], axis=0) / 1e-3
    P = np.abs(np.fft.rfft(du, axis=0)) ** 2
    f = np.fft.rfftfreq(du.shape[0], d=1e-3)
    np.testing.assert_allclose(got.hf_fraction, P[f > 20.0].sum() / P.sum(), rtol=1e-10)
    assert float(got.saturated_fraction) == 0.0  # the trajectory records no saturation
    assert not bool(got.diverged) and np.isinf(float(got.t_diverged))


def test_summary_reads_saturation_and_has_no_surface_without_s():
    tr = _random_traj(seed=1, with_s=False)
    sat = np.zeros(tr.t.shape[0], bool)
    sat[[3, 10, 11, 200]] = True

    class WithSaturation(NamedTuple):
        base: _Traj
        saturated: jnp.ndarray

        def __getattr__(self, name):  # everything else from the base trajectory
            return getattr(self.base, name)

    got = jax.jit(metrics.summarize)(WithSaturation(tr, jnp.asarray(sat)))
    np.testing.assert_allclose(got.saturated_fraction, 4 / sat.size, rtol=1e-15)
    assert np.isnan(float(got.phase_neighbourhood))
    # batched with vmap: one Summary row per trajectory
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), _random_traj(2), _random_traj(3))
    rows = jax.jit(jax.vmap(metrics.summarize))(batch)
    assert rows.stable_max_error.shape == (2, 3) and rows.convergence_time.shape == (2, 2)
    np.testing.assert_allclose(rows.peak_effort[1], np.abs(np.asarray(_random_traj(3).u)).max(axis=0), rtol=1e-15)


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


def test_tuning_report_statistics_over_the_non_diverged_rollouts():
    from tuning import report

    trajs = [_random_traj(seed) for seed in (4, 5, 6, 7)]
    trajs[2] = trajs[2]._replace(diverged=jnp.asarray(True), t_diverged=jnp.asarray(0.2))
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *trajs)
    got = report.summarize(batch, band=1e-3)
    ok = [0, 1, 3]
    t = np.asarray(trajs[0].t)
    S = t >= t[0] + 0.5 * (t[-1] - t[0])
    worst = np.array([np.abs(np.asarray(trajs[i].error)[S]).max() for i in ok])
    assert (got["n"], got["diverged"]) == (4, 1)
    np.testing.assert_allclose(got["mean_stable_error"], worst.mean(), rtol=1e-13)
    np.testing.assert_allclose(got["p95_stable_error"], np.percentile(worst, 95), rtol=1e-13)
    np.testing.assert_allclose(got["effort_rms"], np.mean([np.sqrt(np.mean(np.asarray(trajs[i].u) ** 2)) for i in ok]),
                               rtol=1e-13)
    np.testing.assert_allclose(got["peak_force"], max(np.abs(np.asarray(trajs[i].u)).max() for i in ok), rtol=0)
    k = np.flatnonzero(S)
    tv = [np.mean(np.abs(np.diff(np.asarray(trajs[i].u)[k], axis=0)).sum(axis=0) / (t[k[-1]] - t[k[0]])) for i in ok]
    np.testing.assert_allclose(got["chattering_tv"], np.mean(tv), rtol=1e-12)
    settle = []
    for i in ok:
        out = np.flatnonzero(np.abs(np.asarray(trajs[i].error)).max(axis=1) >= 1e-3)
        settle.append(np.inf if out[-1] == t.size - 1 else t[out[-1] + 1])
    assert got["convergence_time"] == (max(settle) if np.isfinite(max(settle)) else None)
    assert got["saturated_fraction"] == 0.0 and got["convergence_band"] == 1e-3
