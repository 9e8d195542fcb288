"""Drives in the loop (jaxrobot.sim.Actuator): magnitude limit, slew rate, transport
delay, what the controller sees, anti-windup, and the held-out signal families.

Every expectation is closed form or an independent formulation (a controller
that clips its own output under an ideal drive), never the code's own output."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot.control import hclsmc as hclsmc_lib
from jaxrobot.control import observer as obs_lib
from jaxrobot.control import registry
from jaxrobot.control.base import Controller, Observation, Reference, integration_gate
from jaxrobot.robots import linear
from jaxrobot.scenarios import multisine_reference, step_harmonic_disturbance
from jaxrobot.sim import Actuator, SimConfig, simulate
from pdutil import PD, PDGains, zero_reference

DT = 0.01
P1 = linear.default_params(n=1)
X0 = jnp.array([1.0, 0.0])


def _const(value):
    """A controller that demands u(t) = value(t) and records what it was told about the drive."""

    def step(gains, state, obs, model_fn, dt):
        return value(obs.t), state, {"u_applied": obs.u_applied, "saturated": obs.saturated}

    return Controller(init=lambda g, o, m: (), step=step)


def _sim(ctrl, act, n_steps=20, gains=(), x0=X0):
    cfg = SimConfig(dt=DT, horizon=n_steps * DT, actuator=act)
    return simulate(linear.plant, ctrl, gains, P1, P1, x0, zero_reference(1), None, cfg)


def test_demand_beyond_the_limit_gets_exactly_the_limit():
    g = PDGains(jnp.array([400.0]), jnp.array([40.0]))  # demands −400 N at e = 1
    tr = _sim(PD, Actuator(limit=2.5), n_steps=60, gains=g)
    u, dem = np.asarray(tr.u[:, 0]), np.asarray(tr.u_demand[:, 0])
    assert np.abs(dem).max() > 100  # the law really asks for more
    np.testing.assert_array_equal(u, np.clip(dem, -2.5, 2.5))
    assert np.abs(u).max() == 2.5
    np.testing.assert_array_equal(np.asarray(tr.saturated), np.abs(dem) > 2.5)

    # independent formulation: a PD that clips its own output, ideal drive
    def clipped(gains, state, obs, model_fn, dt):
        u, state, info = PD.step(gains, state, obs, model_fn, dt)
        return jnp.clip(u, -2.5, 2.5), state, info

    ref = _sim(Controller(init=PD.init, step=clipped), None, n_steps=60, gains=g)
    np.testing.assert_allclose(np.asarray(tr.y), np.asarray(ref.y), rtol=0, atol=1e-15)
    # first period under a held −2.5 N: y(dt) = 1 − 2.5 dt²/2 (unit mass, no spring)
    assert float(tr.y[1, 0]) == pytest.approx(1.0 - 2.5 * DT**2 / 2, rel=1e-12)


def test_no_actuator_applies_the_demand_and_flags_nothing():
    g = PDGains(jnp.array([400.0]), jnp.array([40.0]))
    tr = _sim(PD, None, gains=g)
    np.testing.assert_array_equal(np.asarray(tr.u), np.asarray(tr.u_demand))
    assert not np.any(np.asarray(tr.saturated))


def test_controller_sees_the_applied_input_of_the_last_period():
    ctrl = _const(lambda t: jnp.array([10.0]) * jnp.cos(7.0 * t))
    tr = _sim(ctrl, Actuator(limit=4.0))
    seen, applied = np.asarray(tr.info["u_applied"][:, 0]), np.asarray(tr.u[:, 0])
    assert seen[0] == 0.0
    np.testing.assert_array_equal(seen[1:], applied[:-1])
    np.testing.assert_array_equal(np.asarray(tr.info["saturated"][1:, 0]), np.asarray(tr.saturated[:-1]))


def test_slew_rate_limit_ramps_a_step_demand():
    D, r = 3.0, 50.0  # demand 3 N, slew 50 N/s: 0.5 N per period, reached after 6 periods
    tr = _sim(_const(lambda t: jnp.array([D])), Actuator(slew=r))
    k = np.arange(20)
    np.testing.assert_allclose(np.asarray(tr.u[:, 0]), np.minimum(D, (k + 1) * r * DT), rtol=1e-14)
    np.testing.assert_array_equal(np.asarray(tr.saturated), (k + 1) * r * DT < D - 1e-12)


def test_one_period_transport_delay():
    demand = lambda t: jnp.array([1.0 + 5.0 * t])
    tr = _sim(_const(demand), Actuator(delay=1))
    u, dem = np.asarray(tr.u[:, 0]), np.asarray(tr.u_demand[:, 0])
    assert u[0] == 0.0
    np.testing.assert_array_equal(u[1:], dem[:-1])
    assert not np.any(np.asarray(tr.saturated))  # a delay limits nothing


def test_bad_actuator_is_refused():
    for bad, match in ((Actuator(limit=0.0), "limit"), (Actuator(slew=-1.0), "slew"),
                       (Actuator(delay=2), "delay"), (Actuator(limit=float("nan")), "limit")):
        with pytest.raises(ValueError, match=match):
            _sim(PD, bad, gains=PDGains(jnp.ones(1), jnp.ones(1)))


def test_observer_integrates_the_applied_input():
    # Independent: advancing with u_applied from a record made with B must equal advancing
    # a state recorded with the force that input really produces, F = B u_applied.
    gains = obs_lib.ObserverGains(L=jnp.full(2, 50.0), k1o=jnp.full(2, 5.0), alpha_o=jnp.full(2, 40.0),
                                  k2o=jnp.ones(2), beta_o=jnp.ones(2), p_o=jnp.asarray(1.0))
    M = jnp.array([[2.0, 0.3], [0.3, 1.0]])
    B = jnp.array([[1.0, 0.2], [-0.4, 1.5]])
    h = jnp.array([0.7, -0.2])
    u_dem, u_app = jnp.array([9.0, -8.0]), jnp.array([2.0, -1.5])
    yd0, yd1 = jnp.array([0.1, -0.2]), jnp.array([0.12, -0.25])
    st = obs_lib.init(yd0)
    rec = obs_lib.record(st, M, h, B @ u_dem, yd0, B)
    ref = obs_lib.record(st, M, h, B @ u_app, yd0)
    a = obs_lib.advance(gains, rec, yd1, 1e-3, 4, u_applied=u_app)
    b = obs_lib.advance(gains, ref, yd1, 1e-3, 4)
    np.testing.assert_allclose(a.z1, b.z1, rtol=1e-13)
    np.testing.assert_allclose(a.z2, b.z2, rtol=1e-13, atol=1e-15)
    c = obs_lib.advance(gains, rec, yd1, 1e-3, 4)  # the demand's f0: a different estimate
    assert float(jnp.max(jnp.abs(c.z1 - a.z1))) > 1e-4


def test_hclsmc_integral_is_frozen_while_saturated():
    ctrl = hclsmc_lib.hclsmc(observer=False)
    g = registry.default_gains("hclsmc")
    ref = Reference(y=jnp.zeros(3), yd=jnp.zeros(3), ydd=jnp.zeros(3))
    model_fn = lambda y, yd: linear.control_model(linear.default_params(3), y, yd)
    y = jnp.array([0.1, -0.2, 0.3])
    base = Observation(t=jnp.asarray(0.0), y=y, yd=jnp.zeros(3), ref=ref)
    st = ctrl.init(g, base, model_fn)
    for sat, want in ((None, 0.01 * y), (jnp.array([False] * 3), 0.01 * y), (jnp.array([False, True, False]), 0 * y)):
        _, new, _ = ctrl.step(g, st, base._replace(saturated=sat), model_fn, 0.01)
        np.testing.assert_allclose(new.integral, want, rtol=1e-15)
    assert float(integration_gate(base._replace(saturated=jnp.array([True, False])))) == 0.0


def test_hclsmc_observer_estimate_does_not_wind_up_at_the_limit():
    # Unit-mass double integrators with a constant disturbance d; the law demands far more
    # than the 1.5 N drive can give for the first ≈ 0.3 s. An observer fed the demand would
    # attribute B(u_dem − u) to d; fed the applied input it keeps d̂ ≈ d through saturation.
    n, d = 3, jnp.array([0.5, -0.3, 0.2])
    p = linear.default_params(n)
    ctrl = registry.make("hclsmc_observer")
    g = registry.default_gains("hclsmc_observer")
    x0 = jnp.concatenate([jnp.array([0.3, -0.3, 0.25]), jnp.zeros(n)])
    cfg = SimConfig(dt=1e-3, horizon=1.0, actuator=Actuator(limit=1.5))
    tr = jax.jit(lambda: simulate(linear.plant, ctrl, g, p, p, x0, zero_reference(n), lambda t: d, cfg))()
    sat = np.asarray(tr.saturated)
    assert sat[:100].all()  # saturated for at least 0.1 s
    est = np.asarray(tr.info["d_hat"])
    window = slice(50, int(np.argmin(sat)))  # after the observer's own transient (≈ 5/L), while saturated
    np.testing.assert_allclose(est[window], np.broadcast_to(d, est[window].shape), atol=0.02)
    assert not bool(tr.diverged)


def test_multisine_reference_derivatives():
    ref = multisine_reference([0.5, 0.0], [[0.1, 0.2], [0.03, 0.01]], [[1.0, 2.0], [5.0, 7.0]], [[0.0, 1.0], [0.5, 0.0]])
    t = jnp.asarray(0.37)
    y = lambda s: ref(s).y
    np.testing.assert_allclose(ref(t).yd, jax.jacfwd(y)(t), rtol=1e-12)
    np.testing.assert_allclose(ref(t).ydd, jax.jacfwd(jax.jacfwd(y))(t), rtol=1e-12)
    want0 = 0.5 + 0.1 * np.sin(0.37) + 0.03 * np.sin(5 * 0.37 + 0.5)
    assert float(ref(t).y[0]) == pytest.approx(want0, rel=1e-14)


def test_step_harmonic_disturbance_values():
    d = step_harmonic_disturbance([[1.0]], [[2.0]], 0.005, [[0.3]], [[4.0]], [[0.0]])
    assert float(d(jnp.asarray(0.5))[0]) == pytest.approx(0.3 * np.sin(2.0), abs=1e-12)  # before the step
    assert float(d(jnp.asarray(1.0))[0]) == pytest.approx(1.0 + 0.3 * np.sin(4.0), rel=1e-12)  # half height
    assert float(d(jnp.asarray(1.5))[0]) == pytest.approx(2.0 + 0.3 * np.sin(6.0), rel=1e-12)
