"""Reaching laws (scalar systems simulated independently) and the HCL disturbance observer."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot.control import observer as obs_lib
from jaxrobot.control import reaching
from jaxrobot.control.base import Controller, Reference
from jaxrobot.robots import linear
from jaxrobot.sim import SimConfig, simulate
from helpers import central_difference

GAINS = dict(k1=2.0, alpha=5.0, k2=0.3, beta=1.5)


def R_numpy(s, k1, alpha, k2, beta, p):
    # independent formulation: sign(s) (k1 tanh(α|s|) + k2 |s|^p sinh(β|s|))
    a = np.abs(s)
    return np.sign(s) * (k1 * np.tanh(alpha * a) + k2 * a**p * np.sinh(beta * a))


@pytest.mark.parametrize("p", [0.3, 1.0, 2.5])
def test_double_hyperbolic_values_odd_monotone(p):
    s = np.linspace(-3.0, 3.0, 601)
    R = np.asarray(reaching.double_hyperbolic(jnp.asarray(s), p=p, **GAINS))
    np.testing.assert_allclose(R, R_numpy(s, p=p, **GAINS), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(R, -R[::-1], rtol=1e-14, atol=1e-14)  # odd (grid is symmetric)
    assert np.all(np.diff(R) > 0)  # strictly increasing
    dR = jax.vmap(jax.grad(lambda x: reaching.double_hyperbolic(x, p=p, **GAINS)))(jnp.asarray(s))
    assert np.all(np.asarray(dR) > 0)


@pytest.mark.parametrize("p", [0.3, 1.0, 2.5])
def test_double_hyperbolic_gradient_at_zero(p):
    grads = jax.grad(lambda s, *g: reaching.double_hyperbolic(s, *g), argnums=(0, 1, 2, 3, 4, 5))(
        0.0, GAINS["k1"], GAINS["alpha"], GAINS["k2"], GAINS["beta"], p
    )
    assert all(np.isfinite(np.asarray(g)) for g in grads)
    np.testing.assert_allclose(grads[0], GAINS["k1"] * GAINS["alpha"], rtol=1e-14)  # R'(0) = k1 α
    # FD slope of the independent formula confirms it; the far-field term adds
    # k2 β h^p to the secant slope (true derivative 0, reached slowly for p < 1)
    h = 1e-6
    fd = central_difference(lambda s: R_numpy(s, p=p, **GAINS), 0.0, eps=h)
    assert abs(fd - grads[0]) <= 1.01 * GAINS["k2"] * GAINS["beta"] * h**p + 1e-6
    # second-order: grads w.r.t. s of grad (curvature) must also be finite at 0
    d2 = jax.grad(jax.grad(lambda s: reaching.double_hyperbolic(s, p=p, **GAINS)))(0.0)
    assert np.isfinite(d2)


def _simulate_scalar(law, s0, delta, T, dt):
    """RK4 of ṡ = −R(s) + δ(t) (independent of the controller code)."""

    def f(t, s):
        return -law(s) + delta(t)

    def body(s, t):
        k1 = f(t, s)
        k2 = f(t + dt / 2, s + dt / 2 * k1)
        k3 = f(t + dt / 2, s + dt / 2 * k2)
        k4 = f(t + dt, s + dt * k3)
        s_new = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s_new, s_new

    ts = jnp.arange(int(round(T / dt))) * dt
    _, traj = jax.lax.scan(body, jnp.asarray(s0, float), ts)
    return np.asarray(ts + dt), np.asarray(traj)


def test_settled_band_bounds_sliding_variable():
    k1, alpha, D = 2.0, 5.0, 1.5
    band = float(reaching.settled_band(k1, alpha, D))
    np.testing.assert_allclose(band, np.arctanh(D / k1) / alpha, rtol=1e-14)
    # k2 = 0 and a constant worst-case δ = D: s settles exactly on the band
    law0 = functools.partial(reaching.double_hyperbolic, k1=k1, alpha=alpha, k2=0.0, beta=1.0, p=1.0)
    t, s = _simulate_scalar(law0, 1.0, lambda t: D, T=6.0, dt=1e-3)  # reaches at ≈ 1.6 s
    np.testing.assert_allclose(s[-1], band, rtol=1e-6)
    # with the sinh term and a time-varying δ (|δ| ≤ D) it stays inside the band
    law = functools.partial(reaching.double_hyperbolic, k1=k1, alpha=alpha, k2=0.3, beta=1.5, p=1.0)
    for s0 in (3.0, -3.0):
        t, s = _simulate_scalar(law, s0, lambda t: D * jnp.sin(7.0 * t + 0.3), T=4.0, dt=1e-3)
        late = np.abs(s[t > 1.0])
        assert late.max() <= band
        assert late.max() > 0.3 * band  # the bound is not vacuous here
    assert np.isinf(reaching.settled_band(1.0, 1.0, 1.0))


def test_classical_laws_reaching_times():
    s0, k, q = 1.0, 2.0, 3.0
    dt = 1e-4
    # constant rate: s reaches 0 at s0/k; exponential: at ln(1 + q s0/k)/q
    for law, t_reach in (
        (functools.partial(reaching.constant_rate, k=k), s0 / k),
        (functools.partial(reaching.exponential, k=k, q=q), np.log(1 + q * s0 / k) / q),
    ):
        t, s = _simulate_scalar(law, s0, lambda t: 0.0, T=1.0, dt=dt)
        # with the exact sign, s then stays in a band of order k·dt around 0
        assert s.min() > -2 * k * dt and np.any(s <= k * dt)
        first = t[np.argmax(s <= k * dt)]
        assert abs(first - t_reach) < 3 * dt
        assert np.abs(s[t > t_reach + 0.01]).max() < 2 * k * dt
    # smoothed sign: the same law is C¹, with slope k/eps at 0
    g = jax.grad(lambda x: reaching.constant_rate(x, k, eps=0.01))(0.0)
    np.testing.assert_allclose(g, k / 0.01, rtol=1e-12)
    np.testing.assert_allclose(reaching.exponential(0.5, k, q, eps=0.01), k * np.tanh(50.0) + q * 0.5, rtol=1e-12)


# --------------------------------------------------------------------------
# Observer on a synthetic plant: known input, known disturbance.

L_OBS = 40.0
OBS_GAINS = obs_lib.ObserverGains(L=jnp.full(3, L_OBS), k1o=jnp.full(3, 8.0), alpha_o=jnp.full(3, 40.0),
                                  k2o=jnp.full(3, 0.5), beta_o=jnp.full(3, 1.0), p_o=jnp.asarray(1.5))


def _open_loop_observer(substeps=4):
    """A 'controller' applying a known input u(t) and running the observer on the measurements."""

    def init(gains, obs, model_fn):
        return obs_lib.init(obs.yd)

    def step(gains, state, obs, model_fn, dt):
        model = model_fn(obs.y, obs.yd)
        state = obs_lib.advance(gains, state, obs.yd, dt, substeps)
        d_hat = obs_lib.estimate(state, model.M)
        F = jnp.array([jnp.sin(3.0 * obs.t), 0.5 * jnp.cos(2.0 * obs.t), -0.2]) - 2.0 * obs.yd - 4.0 * obs.y
        u = jnp.linalg.solve(model.B, F)
        state = obs_lib.record(state, model.M, model.h, F, obs.yd)
        return u, state, {"s": jnp.zeros(3), "F": F, "d_hat": d_hat}

    return Controller(init=init, step=step, validate=obs_lib.validate)


def _plant():
    M = jnp.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 0.5]])
    return linear.Params(M=M, D=0.5 * jnp.eye(3), K=jnp.diag(jnp.array([1.0, 2.0, 0.0])))


def _zero_ref(t):
    z = jnp.zeros(3)
    return Reference(z, z, z)


def _const_dist(t):
    return jnp.array([1.5, -0.8, 0.4])


def _sine_dist(t):
    return jnp.array([1.5, -0.8, 0.4]) * jnp.sin(2.0 * t)


@pytest.mark.parametrize("kind", ["constant", "sinusoid"])
def test_observer_recovers_disturbance(kind):
    params = _plant()
    dist = _const_dist if kind == "constant" else _sine_dist
    cfg = SimConfig(dt=1e-3, horizon=0.8)
    tr = jax.jit(lambda g: simulate(linear.plant, _open_loop_observer(), g, params, params,
                                    jnp.zeros(6), _zero_ref, dist, cfg))(OBS_GAINS)
    t, d, d_hat = np.asarray(tr.t), np.asarray(tr.d), np.asarray(tr.info["d_hat"])
    err = np.linalg.norm(d_hat - d, axis=1)
    amp = np.linalg.norm(np.array([1.5, -0.8, 0.4]))
    # the slow pole of the linearised error (λ² + cλ + Lc, c = k1o αo) is faster than L
    c = 8.0 * 40.0
    slow = (c - np.sqrt(c * c - 4 * L_OBS * c)) / 2
    assert slow > L_OBS
    after = t >= 4.0 / L_OBS  # e^{-4} ≈ 2 % of the initial error, ×1.2 for the fast pole's mixing
    if kind == "constant":
        assert err[after].max() < 0.05 * amp
        # converged up to the sampled-data bias: f0 is held over a period while
        # the true M⁻¹(F − h) drifts, a bias of order dt/2·|ḟ0| ≈ 1e-3 here
        assert err[-100:].max() < 1e-3 * amp
        assert err[t < 0.5 / L_OBS].min() > 0.5 * amp  # it did have to converge
    else:
        # lag of a first-order estimator: |D̃| ≈ |Ḋ|/L = ω/L of the amplitude (5 %); allow 1.5×
        assert err[after].max() < 1.5 * 2.0 / L_OBS * amp
        assert err[after].max() > 0.2 * 2.0 / L_OBS * amp


def test_observer_validate():
    obs_lib.validate(OBS_GAINS)
    with pytest.raises(ValueError, match="L"):
        obs_lib.validate(OBS_GAINS._replace(L=jnp.array([1.0, -1.0, 1.0])))
    with pytest.raises(ValueError, match="p_o"):
        obs_lib.validate(OBS_GAINS._replace(p_o=jnp.asarray(0.0)))
    with pytest.raises(ValueError, match="beta_o"):
        obs_lib.validate(OBS_GAINS._replace(beta_o=jnp.ones(2)))
