"""Delta 3-RUU (MODELS.md §5.2), built from its description.

Independent references: the sanity figures of MODELS.md §5.2 and the elbow
formula written out here; Pinocchio's ``constraintDynamics`` of a model built
from the same description; the screw route against the branch-chain +
Udwadia–Kalaba route, whose loop closure must hold over 10 s; the quintic path
of scenario D against finite differences.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot import robots
from jaxrobot.robots import delta
from jaxrobot.robots import parallel as pr
from jaxrobot.sim import rk4_step_rolled

ROBOT = delta.ROBOT


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def _elbows(q):
    """E_i = (r0 + l1 cos q_i) u_i − l1 sin q_i e_z (MODELS.md §5.2)."""
    g = np.radians([0.0, 120.0, 240.0])
    u = np.stack([np.cos(g), np.sin(g), 0 * g], -1)
    return (0.330 + 0.420 * np.cos(q))[:, None] * u - (0.420 * np.sin(q))[:, None] * np.eye(3)[2], u


def test_sanity_figures():
    p = delta.default_params()
    fk = jax.jit(ROBOT.forward_kinematics)
    for q_deg, P in (((30, 30, 30), (0.0, 0.0, -1.0986)), ((20, 35, 45), (0.1806, 0.0836, -1.1082))):
        q = np.radians(np.array(q_deg, float))
        Pn = np.asarray(fk(p, jnp.asarray(q)))
        assert np.max(np.abs(Pn - P)) < 5e-5
        E, u = _elbows(q)
        assert np.max(np.abs(np.linalg.norm(Pn + 0.125 * u - E, axis=1) - 1.055)) < 1e-12
    statics = jax.jit(lambda P: (ROBOT.actuated_values(p, P), ROBOT.inverse_dynamics(p, P, 0 * P, 0 * P)))
    for P, q_deg, tau in (((0.0, 0.0, -1.05), 24.424, -19.91), ((0.0, 0.0, -0.90), 6.57, -20.07)):
        q, t = (np.asarray(v) for v in statics(jnp.asarray(P)))
        assert np.all(np.abs(np.degrees(q) - q_deg) < 5e-3)
        assert np.all(np.abs(t - tau) < 5e-3)
    spec = robots.get("delta")
    assert spec.actuator_limit == (100.0, 100.0, 100.0) and spec.coordinates == ("x", "y", "z")


def test_matches_pinocchio_constrained_dynamics():
    pytest.importorskip("pinocchio")
    from experiments.peers import pinocchio_parallel as pp

    params = pr.with_friction(delta.default_params(), viscous=0.5, coulomb=1.0, v_s=0.01)
    rng = np.random.default_rng(0)
    n = 128
    r, phi = 0.4 * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    y = np.stack([r * np.cos(phi), r * np.sin(phi), -1.12 + 0.3 * rng.random(n)], -1)
    yd, u, d = rng.normal(size=(n, 3)), 40 * rng.normal(size=(n, 3)), 5 * rng.normal(size=(n, 3))

    @jax.jit
    def ours(y, yd, u, d):
        def one(y, yd, u, d):
            q = ROBOT.full_coordinates(params, y)
            return q, ROBOT.rate_map(params, q) @ yd, ROBOT.forward_dynamics(params, y, yd, u, d)
        return jax.vmap(one)(y, yd, u, d)

    q, qd, a = (np.asarray(v) for v in ours(*map(jnp.asarray, (y, yd, u, d))))
    peer = pp.build(delta.DESCRIPTION, params)
    worst = 0.0
    for k in range(n):
        gap, vel = pp.loop_gaps(peer, q[k], qd[k])
        assert gap < 1e-12 and vel < 1e-11
        worst = max(worst, _rel(a[k], pp.forward_dynamics(peer, q[k], qd[k], u[k], d[k])))
    assert worst < 1e-8, worst


UK = pr.build(delta.DESCRIPTION, route="uk")


@functools.partial(jax.jit, static_argnums=(1, 2))
def _uk_run(s0, h, n):
    """U-K plant under holding torques plus arm springs; Baumgarte + projection after each step.
    Also returns the U-K and the screw-route accelerations at the initial state."""
    p = delta.default_params()
    P0, Pd0 = s0[UK.n_q - 3:UK.n_q], s0[2 * UK.n_q - 3:]
    plant = UK.plant()
    u0 = ROBOT.inverse_dynamics(p, P0, jnp.zeros(3), jnp.zeros(3))
    q0 = ROBOT.actuated_values(p, P0)
    act = jnp.asarray(UK._act_idx())
    torque = lambda s: u0 - 200.0 * (s[act] - q0)
    f = lambda t, s: plant.dynamics(p, s, torque(s), jnp.zeros(3))

    def step(s, _):
        s = plant.project(p, rk4_step_rolled(f, s, 0.0, h))
        return s, jnp.max(jnp.abs(UK.constraint_residual(p, s[:UK.n_q])))

    sN, res = jax.lax.scan(step, s0, None, length=n)
    a_uk = f(0.0, s0)[-3:]  # moving (Ṗ ≠ 0), holding torques
    a_screw = ROBOT.forward_dynamics(p, P0, Pd0, torque(s0))
    return sN, res, a_uk, a_screw


def test_uk_route_agrees_and_keeps_the_loops_closed_over_10_s():
    p = delta.default_params()
    s0 = jax.jit(UK.plant().init_state)(p, jnp.array([0.05, -0.03, -0.95]), jnp.array([0.2, -0.1, 0.3]))
    sN, res, a_uk, a_screw = _uk_run(s0, 5e-3, 2000)  # 10 s
    assert _rel(a_uk, a_screw) < 1e-11  # branch chains + U-K = screw route
    assert float(np.max(np.asarray(res))) <= 1e-10
    assert np.all(np.isfinite(np.asarray(sN)))
    y = np.asarray(sN[UK.n_q - 3:UK.n_q])
    assert np.hypot(y[0], y[1]) < 0.45 and -1.15 < y[2] < -0.78  # it stayed in the workspace


def test_adept_cycle_reference():
    scen = robots.get("delta").scenario()
    assert scen.config.n_steps == 3200
    ref = jax.jit(jax.vmap(scen.reference))
    W, T = delta.adept_cycle()
    breaks = np.concatenate([[0.0], np.cumsum(T)])
    at = ref(jnp.asarray(breaks))
    assert np.max(np.abs(np.asarray(at.y) - W)) < 1e-15
    assert np.max(np.abs(np.asarray(at.yd))) < 1e-15 and np.max(np.abs(np.asarray(at.ydd))) < 1e-12
    t = jnp.linspace(0.01, 3.19, 200)
    h = 1e-6
    r0, rp, rm = ref(t), ref(t + h), ref(t - h)
    assert np.max(np.abs((rp.y - rm.y) / (2 * h) - r0.yd)) < 1e-6
    assert np.max(np.abs((rp.yd - rm.yd) / (2 * h) - r0.ydd)) < 1e-4
    # 25 mm up, 305 mm across, peak speed of a quintic = 1.875 Δ / T
    mid = scen.reference(jnp.asarray(0.15 + 0.25))
    assert abs(float(mid.yd[0]) - 1.875 * 0.305 / 0.5) < 1e-12 and abs(float(mid.y[0])) < 1e-15
    assert np.allclose(np.asarray(scen.state0[:3]), W[0])


def test_scenario_d_runs():
    from jaxrobot import scenarios as sc
    from jaxrobot.control import registry

    spec = robots.get("delta")
    scen = spec.scenario(horizon=0.1)
    tr = jax.jit(lambda g: sc.run(scen, registry.make("ctc"), g))(spec.default_gains("ctc"))
    assert not bool(tr.diverged)
    assert np.abs(np.asarray(tr.error)).max() < 1e-3
    assert np.abs(np.asarray(tr.u)).max() <= 100.0 + 1e-9
