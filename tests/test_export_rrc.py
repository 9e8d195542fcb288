"""MJCF export of the 3-RRC (C cuts as slide sleeves + connect) against MuJoCo.

MuJoCo loads ``python -m jaxrobot.export rrc``; its constrained accelerations and a
20 ms open-loop motion agree with the builder's screw-route dynamics of the same
description and with ``robots/rrc.py``'s hand-written reduced dynamics (frictionless:
the description, hence the export, carries no C-joint friction). The tolerances are
MuJoCo's constraint softness: with impedance 0.9999 its loop closures give way by
about 1e-4 of the constraint force, so the accelerations agree to a few 1e-4
relative (the sleeve's small mass raises its inverse weight, hence the softness,
above the Stewart's) and the motion to within 1e-4 of the displacement (measured
far below: over 20 ms the soft part barely integrates).
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot import export
from jaxrobot.sim import rk4_step_rolled
from jaxrobot.robots import descriptions as D
from jaxrobot.robots import parallel as pr
from jaxrobot.robots import rrc

mujoco = pytest.importorskip("mujoco")

DESC = D.rrc()
ROBOT = pr.build(DESC)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("mjcf") / "rrc.xml"
    assert export.main(["rrc", "--out", str(path)]) == 0  # the CLI accepts the hand-written robot's name
    return mujoco.MjModel.from_xml_path(str(path))


def _set_state(m, data, p, q, qd, u):
    s, sd = export.sleeve_state(DESC, p, q, qd)
    idx = export.qpos_index(DESC)
    data.qpos[idx], data.qvel[idx] = q, qd
    data.qpos[export.sleeve_index(DESC)], data.qvel[export.sleeve_index(DESC)] = s, sd
    data.ctrl[:] = 0.0
    data.ctrl[:3] = u
    mujoco.mj_forward(m, data)


def test_structure_and_cli(model):
    assert model.nq == 3 + 3 + 3 * 2 and model.neq == 3  # platform, sleeves, legs; one connect per leg
    assert model.nu == 6
    p = rrc.default_params()  # the sleeves' mass is lent by the links: the total is the robot's
    total = float(p.mp + 3 * (p.m1 + p.m2))
    assert abs(model.body_mass.sum() - total) < 1e-8 * total
    assert np.all(model.body_mass[[model.body(f"limb{i}_sleeve").id for i in (1, 2, 3)]] > 0.01)
    with pytest.raises(SystemExit):
        export.main(["linear"])  # not built from a description: a clear CLI error


def test_accelerations_match(model):
    data = mujoco.MjData(model)
    p = ROBOT.default_params()
    ph = rrc.without_friction(rrc.default_params())
    idx = export.qpos_index(DESC)
    act = export.qpos_index(DESC)[[0, 2, 4]]  # θ_i1 of each limb in MuJoCo's order
    rng = np.random.default_rng(5)
    fq, rmap = jax.jit(ROBOT.full_coordinates), jax.jit(ROBOT.rate_map)
    fd = jax.jit(ROBOT.forward_dynamics)
    fd_hand = jax.jit(rrc.reduced_forward_dynamics)
    worst = worst_hand = 0.0
    for _ in range(5):
        y = rng.uniform(-0.05, 0.05, 3)
        yd = rng.uniform(-0.2, 0.2, 3)
        u = rng.uniform(-3.0, 3.0, 3)
        q = np.asarray(fq(p, jnp.asarray(y)))
        qd = np.asarray(rmap(p, jnp.asarray(q)) @ yd)
        _set_state(model, data, p, q, qd, u)
        assert np.max(np.abs(data.efc_pos)) < 1e-12  # a consistent state: the loops are closed
        worst = max(worst, _rel(data.qacc[idx[-3:]], fd(p, jnp.asarray(y), jnp.asarray(yd), jnp.asarray(u))))
        th1, th1d = q[[0, 2, 4]], qd[[0, 2, 4]]
        ref = fd_hand(ph, jnp.asarray(th1), jnp.asarray(th1d), jnp.asarray(u))
        worst_hand = max(worst_hand, _rel(data.qacc[act], ref))
    # measured ≈ 1.1e-4 (p̈) and 2.8e-4 (θ̈1, smaller entries): MuJoCo's softness, R = 1e-4 · invweight
    assert worst < 3e-4 and worst_hand < 6e-4


def test_open_loop_motion_matches(model):
    data = mujoco.MjData(model)
    p = ROBOT.default_params()
    idx = export.qpos_index(DESC)
    y0 = jnp.array([0.02, -0.01, 0.015])
    yd0 = jnp.array([0.10, -0.05, 0.08])
    # holding torques + a constant offset: the platform accelerates away
    u0 = np.asarray(jax.jit(ROBOT.inverse_dynamics)(p, y0, jnp.zeros(3), jnp.zeros(3))) + 0.5
    q0 = np.asarray(jax.jit(ROBOT.full_coordinates)(p, y0))
    qd0 = np.asarray(jax.jit(ROBOT.rate_map)(p, jnp.asarray(q0)) @ yd0)
    _set_state(model, data, p, q0, qd0, u0)
    for _ in range(200):  # 200 × 1e-4 s
        mujoco.mj_step(model, data)
    s0 = jnp.concatenate([y0, yd0])
    f = lambda t, s: ROBOT.plant().dynamics(p, s, jnp.asarray(u0), jnp.zeros(3))
    sN = jax.jit(lambda s: jax.lax.fori_loop(0, 20, lambda i, s: rk4_step_rolled(f, s, 0.0, 1e-3), s))(s0)
    moved = np.max(np.abs(np.asarray(sN[:3] - y0)))
    err = np.max(np.abs(data.qpos[idx[-3:]] - np.asarray(sN[:3])))
    assert moved > 1e-3  # it did move
    assert err < 1e-4 * moved
