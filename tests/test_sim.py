"""Closed-loop simulator: integrator order, sampled-data PD against the exact
discrete-time solution, vmap/jit/grad behaviour, divergence flags, remat."""
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import pytest

from jaxrobot.robots import linear
from jaxrobot.scenarios import harmonic_disturbance, sinusoid_reference
from jaxrobot.sim import SimConfig, check_simulation, rk4_step, rk4_step_rolled, simulate
from helpers import assert_close, central_difference
from jaxrobot.control.base import Controller
from pdutil import PD, PDGains, zero_reference


ZERO = zero_reference(1)


def test_rk4_is_fourth_order():
    # Undamped oscillator ÿ = −ω² y, exact y = cos ωt; error at t = 1 vs h.
    w = 3.0
    f = lambda t, x: jnp.array([x[1], -w * w * x[0]])
    errs = []
    hs = [0.1, 0.05, 0.025, 0.0125]
    for h in hs:
        x = jnp.array([1.0, 0.0])
        for k in range(int(round(1.0 / h))):
            x = rk4_step(f, x, k * h, h)
        errs.append(np.hypot(float(x[0]) - np.cos(w), float(x[1]) / w + np.sin(w)))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 3.8 < slope < 4.3, slope


@pytest.mark.parametrize("unroll", [False, True])
def test_rk4_order_through_simulate(unroll):
    # The same through the simulator's sub-steps (controller output zero).
    params = linear.default_params(n=1, mass=1.0, stiffness=4.0)
    x0 = jnp.array([1.0, 0.0])
    gains = PDGains(jnp.zeros(1), jnp.zeros(1))
    errs = []
    subs = [2, 4, 8]
    for s in subs:
        cfg = SimConfig(dt=0.2, substeps=s, horizon=2.0, unroll_rk4=unroll)
        tr = simulate(linear.plant, PD, gains, params, params, x0, ZERO, None, cfg)
        errs.append(abs(float(tr.final_state[0]) - np.cos(2.0 * 2.0)))
    slope = np.polyfit(np.log(0.2 / np.array(subs)), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.3, slope


def test_rolled_and_unrolled_rk4_agree():
    f = lambda t, x: jnp.array([x[1], -4.0 * x[0] + jnp.sin(3.0 * t)])
    x = jnp.array([0.3, -0.2])
    np.testing.assert_allclose(rk4_step_rolled(f, x, 0.7, 0.05), rk4_step(f, x, 0.7, 0.05), rtol=1e-15, atol=1e-16)


def test_rolled_rk4_derivatives_match_central_differences():
    # the rolled step checkpoints its stage (reverse mode recomputes it): jvp and vjp must still be the
    # derivative of the step, checked against central differences (float64, h = 1e-6, O(h²) ≈ 1e-12)
    w = jnp.array([4.0, 0.5])  # stiffness, damping: also differentiated (closed over by f)

    def step(z):
        x, p = z[:2], z[2:]
        f = lambda t, y: jnp.array([y[1], -p[0] * jnp.sin(y[0]) - p[1] * y[1] + jnp.cos(3.0 * t)])
        return rk4_step_rolled(f, x, 0.7, 0.05)

    z = jnp.concatenate([jnp.array([0.3, -0.2]), w])
    fd = central_difference(step, z, eps=1e-6)  # (2, 4)
    jac_fwd = jax.jacfwd(step)(z)
    jac_rev = jax.jacrev(step)(z)
    assert_close(jac_fwd, fd, rtol=1e-8, atol=1e-10)
    assert_close(jac_rev, fd, rtol=1e-8, atol=1e-10)
    unrolled = jax.jacrev(lambda z: rk4_step(lambda t, y: jnp.array(
        [y[1], -z[2] * jnp.sin(y[0]) - z[3] * y[1] + jnp.cos(3.0 * t)]), z[:2], 0.7, 0.05))(z)
    assert_close(jac_rev, unrolled, rtol=1e-13, atol=1e-15)


def test_pd_matches_exact_zero_order_hold_solution():
    # Plant ÿ = u, u_k = −kp y_k − kd ẏ_k held over each period: exact
    # x_{k+1} = (Φ − Γ K) x_k with Φ = e^{A dt}, Γ = ∫₀^dt e^{As} ds B.
    kp, kd, dt, n = 40.0, 9.0, 0.01, 200
    A = jnp.array([[0.0, 1.0], [0.0, 0.0]])
    B = jnp.array([[0.0], [1.0]])
    big = jnp.zeros((3, 3)).at[:2, :2].set(A).at[:2, 2:].set(B)
    E = jsl.expm(big * dt)
    Phi, Gam = E[:2, :2], E[:2, 2:]
    K = jnp.array([[kp, kd]])
    x = jnp.array([0.3, -0.1])
    exact = [x]
    for _ in range(n):
        x = (Phi - Gam @ K) @ x
        exact.append(x)
    exact = jnp.stack(exact)
    params = linear.default_params(n=1)
    tr = simulate(linear.plant, PD, PDGains(jnp.array([kp]), jnp.array([kd])), params, params,
                  jnp.array([0.3, -0.1]), ZERO, None, SimConfig(dt=dt, substeps=4, horizon=n * dt))
    got = jnp.concatenate([tr.state, tr.final_state[None]])
    # RK4 on a linear system with h = 2.5 ms: local error ~ (ωh)^5 → 1e-9 overall.
    np.testing.assert_allclose(got, exact, atol=1e-9)
    assert tr.t.shape == (n,) and tr.u.shape == (n, 1)
    np.testing.assert_allclose(tr.u[:, 0], -kp * exact[:-1, 0] - kd * exact[:-1, 1], atol=1e-8)


def _setup(n=2):
    params = linear.default_params(n=n, mass=1.5, damping=0.2, stiffness=1.0)
    ref = sinusoid_reference(np.zeros(n), 0.1 * np.ones(n), 2.0 * np.ones(n), np.zeros(n))
    dist = harmonic_disturbance(0.3 * np.ones(n), 5.0 * np.ones(n), np.zeros(n))
    x0 = jnp.concatenate([0.05 * jnp.ones(n), jnp.zeros(n)])
    return params, ref, dist, x0


def test_vmap_equals_loop_of_single_runs():
    params, ref, _, x0 = _setup()
    cfg = SimConfig(dt=0.01, substeps=2, horizon=0.5)
    amps = jnp.array([[0.0, 0.1], [0.5, 0.2], [1.0, -0.4]])
    dists = harmonic_disturbance(amps[:, None, :], 5.0 * jnp.ones((3, 1, 2)), jnp.zeros((3, 1, 2)))
    gains = PDGains(jnp.array([20.0, 30.0]), jnp.array([5.0, 6.0]))

    def one(dist):
        return simulate(linear.plant, PD, gains, params, params, x0, ref, dist, cfg).state

    batched = jax.vmap(one)(dists)
    for i in range(3):
        single = one(harmonic_disturbance(amps[i], 5.0 * jnp.ones(2), jnp.zeros(2)))
        np.testing.assert_allclose(batched[i], single, rtol=1e-12, atol=1e-14)


def test_second_call_does_not_recompile():
    params, ref, dist, x0 = _setup()
    cfg = SimConfig(dt=0.01, horizon=0.2)
    traces = []

    @jax.jit
    def run(gains, ref, dist):
        traces.append(1)  # runs only while tracing
        return simulate(linear.plant, PD, gains, params, params, x0, ref, dist, cfg).state

    g = PDGains(jnp.array([20.0, 30.0]), jnp.array([5.0, 6.0]))
    run(g, ref, dist).block_until_ready()
    # New numbers everywhere (gains, reference and disturbance parameters): no retrace.
    ref2 = sinusoid_reference(np.ones(2), 0.2 * np.ones(2), 3.0 * np.ones(2), np.ones(2))
    dist2 = harmonic_disturbance(0.1 * np.ones(2), 1.0 * np.ones(2), np.ones(2))
    run(PDGains(g.kp * 2, g.kd * 3), ref2, dist2).block_until_ready()
    assert len(traces) == 1


def _loss(gains, remat=None, horizon=1.0):
    params, ref, dist, x0 = _setup()
    cfg = SimConfig(dt=0.01, substeps=2, horizon=horizon, remat=remat)
    tr = simulate(linear.plant, PD, gains, params, params, x0, ref, dist, cfg)
    return jnp.mean(tr.error**2) + 1e-4 * jnp.mean(tr.u**2)


def test_gradient_wrt_gain_matches_finite_differences():
    g = PDGains(jnp.array([20.0, 30.0]), jnp.array([5.0, 6.0]))
    grad = jax.grad(_loss)(g)
    assert_close(grad, central_difference(jax.jit(_loss), g, eps=1e-5), rtol=1e-6, atol=1e-12, what="grad")


@pytest.mark.parametrize("remat", ["step", "segment"])
def test_remat_gives_same_value_and_gradient(remat):
    g = PDGains(jnp.array([20.0, 30.0]), jnp.array([5.0, 6.0]))
    v0, g0 = jax.value_and_grad(_loss)(g)
    v1, g1 = jax.value_and_grad(lambda x: _loss(x, remat=remat))(g)
    np.testing.assert_allclose(v1, v0, rtol=1e-13)
    for a, b in zip(g1, g0):
        np.testing.assert_allclose(a, b, rtol=1e-11)


def test_divergence_is_flagged_per_sample_without_poisoning_the_batch():
    # ÿ = u with a large *positive* feedback gain diverges; the other sample is a stable PD.
    params = linear.default_params(n=1)
    cfg = SimConfig(dt=0.01, horizon=5.0, bound=1e3)
    gains = PDGains(jnp.array([[20.0], [-2000.0]]), jnp.array([[5.0], [-50.0]]))
    run = jax.vmap(lambda g: simulate(linear.plant, PD, g, params, params, jnp.array([0.1, 0.0]), ZERO, None, cfg))
    tr = run(gains)
    assert not bool(tr.diverged[0]) and bool(tr.diverged[1])
    assert np.isinf(float(tr.t_diverged[0])) and 0.0 < float(tr.t_diverged[1]) < 5.0
    assert np.all(np.isfinite(tr.state)) and np.all(np.isfinite(tr.u))
    assert abs(float(tr.final_state[0, 0])) < 1e-3  # the good sample still converged
    # The loss gradient of the stable sample stays finite.
    gfun = jax.grad(lambda g: jnp.sum(simulate(linear.plant, PD, g, params, params, jnp.array([0.1, 0.0]), ZERO, None, cfg).state ** 2))
    assert np.all(np.isfinite(gfun(PDGains(gains.kp[0], gains.kd[0])).kp))


def test_controller_overflow_at_a_finite_state_is_a_flagged_failure_with_finite_records():
    # regression: a controller whose demand overflows while the state is still finite (a gain
    # pushed to e^16 by a tuner) left its non-finite u, u_demand and info in the record of the
    # failing step, and every loss over the batch was NaN instead of counting the failure
    def step(gains, state, obs, model_fn, dt):
        e = obs.y - obs.ref.y
        u = -gains.kp * jnp.sinh(gains.kd * e)  # sinh(1e4 · 0.1) = inf for the second sample
        return u, state, {"s": u}

    ctrl = Controller(init=lambda gains, obs, model_fn: (), step=step)
    params = linear.default_params(n=1)
    cfg = SimConfig(dt=0.01, horizon=0.5)
    gains = PDGains(jnp.array([[20.0], [20.0]]), jnp.array([[1.0], [1e4]]))
    tr = jax.vmap(lambda g: simulate(linear.plant, ctrl, g, params, params, jnp.array([0.1, 0.0]), ZERO, None, cfg))(gains)
    assert not bool(tr.diverged[0]) and bool(tr.diverged[1])
    assert float(tr.t_diverged[1]) == pytest.approx(0.01)  # the first step's demand is inf
    for name in ("state", "u", "u_demand", "error"):
        assert np.all(np.isfinite(getattr(tr, name))), name
    assert np.all(np.isfinite(tr.info["s"]))
    assert np.all(tr.u[1] == 0.0) and np.all(tr.u_demand[1] == 0.0)  # the frozen robot's input
    np.testing.assert_array_equal(tr.state[1], np.broadcast_to([0.1, 0.0], tr.state[1].shape))
    # the good sample is untouched: bit-identical to a run without the failing one
    alone = simulate(linear.plant, ctrl, PDGains(gains.kp[0], gains.kd[0]), params, params,
                     jnp.array([0.1, 0.0]), ZERO, None, cfg)
    np.testing.assert_array_equal(tr.u[0], alone.u)
    assert np.isfinite(float(jnp.mean(tr.u ** 2) + jnp.mean(tr.error ** 2)))


def test_noise_enters_the_measurement():
    params = linear.default_params(n=1)
    cfg = SimConfig(dt=0.01, horizon=0.1)
    g = PDGains(jnp.array([10.0]), jnp.array([1.0]))
    noise = jnp.zeros((10, 2, 1)).at[:, 0, 0].set(0.01)
    tr = simulate(linear.plant, PD, g, params, params, jnp.zeros(2), ZERO, None, cfg, noise=noise)
    np.testing.assert_allclose(tr.u[0], [-10.0 * 0.01])
    with pytest.raises(ValueError, match="noise must have shape"):
        simulate(linear.plant, PD, g, params, params, jnp.zeros(2), ZERO, None, cfg, noise=noise[:5])


@pytest.mark.parametrize(
    "cfg, match",
    [
        (SimConfig(dt=0.0), "dt must be a positive"),
        (SimConfig(dt=-1e-3), "dt must be a positive"),
        (SimConfig(dt=1e-3, substeps=0), "substeps"),
        (SimConfig(dt=1e-3, substeps=1.5), "substeps"),
        (SimConfig(dt=0.1, horizon=0.05), "shorter than one control period"),
        (SimConfig(dt=0.1, horizon=0.25), "whole number of control periods"),
        (SimConfig(remat="always"), "remat"),
    ],
)
def test_bad_config_raises(cfg, match):
    params = linear.default_params(n=1)
    g = PDGains(jnp.array([1.0]), jnp.array([1.0]))
    with pytest.raises(ValueError, match=match):
        simulate(linear.plant, PD, g, params, params, jnp.zeros(2), ZERO, None, cfg)


def test_check_simulation_rejects_bad_inputs():
    params = linear.default_params(n=1)
    cfg = SimConfig(dt=0.01, horizon=0.1)
    check_simulation(linear.plant, params, params, jnp.zeros(2), ZERO, cfg)  # fine
    with pytest.raises(ValueError, match="not positive definite"):
        bad = params._replace(M=-params.M)
        check_simulation(linear.plant, params, bad, jnp.zeros(2), ZERO, cfg)
    with pytest.raises(ValueError, match="not symmetric"):
        p2 = linear.default_params(n=2)
        check_simulation(linear.plant, p2, p2._replace(M=jnp.array([[1.0, 0.5], [0.0, 1.0]])), jnp.zeros(4),
                         sinusoid_reference(np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2)), cfg)
    with pytest.raises(ValueError, match="state0 must be a vector"):
        check_simulation(linear.plant, params, params, jnp.zeros((2, 1)), ZERO, cfg)
    with pytest.raises(ValueError, match="non-finite"):
        check_simulation(linear.plant, params, params, jnp.array([jnp.nan, 0.0]), ZERO, cfg)
    with pytest.raises(ValueError, match=r"reference.y must have shape \(1,\)"):
        ref3 = sinusoid_reference(np.zeros(3), np.zeros(3), np.ones(3), np.zeros(3))
        check_simulation(linear.plant, params, params, jnp.zeros(2), ref3, cfg)
