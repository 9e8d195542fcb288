"""The parallel-robot builder (jaxrobot.robots.parallel) against the hand-written robots and itself.

- the builder's 3UPS/PU and 3-RRC agree with robots/ups_pu.py and robots/rrc.py (written
  independently, from MODELS.md) to 1e-10 relative at 128 random states;
- the screw route and the branch-chain + Udwadia–Kalaba route agree to round-off;
- the closed-form UPS-leg sums agree with the autodiff screw Jacobians;
- the implicit-function FK gradient matches central differences;
- bad descriptions and poses raise ValueError naming the problem;
- the "your own robot" example of docs/robots.md runs and its printed numbers check out.
"""
from __future__ import annotations

import math
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot.robots import descriptions as D
from jaxrobot.robots import parallel as pr
from jaxrobot.robots import rrc, ups_pu

N_STATES = 128


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def ups_built():
    return pr.build(D.ups_pu())


def _ups_states(key, n):
    k = jax.random.split(key, 5)
    x = jnp.stack([jax.random.uniform(k[0], (n,), minval=0.40, maxval=0.65),
                   *jax.random.uniform(k[1], (2, n), minval=-0.3, maxval=0.3)], -1)
    return x, jax.random.normal(k[2], (n, 3)), 40 * jax.random.normal(k[3], (n, 3)), jax.random.normal(k[4], (n, 3))


def test_ups_pu_builder_matches_hand_written(ups_built):
    x, xd, tau, d = _ups_states(jax.random.PRNGKey(0), N_STATES)
    pb, ph = ups_built.default_params(), ups_pu.default_params()
    # friction on half the samples: it enters both as J^T (tau - c J xd)
    c = jnp.where(jnp.arange(N_STATES) % 2 == 0, 0.0, 5.0)

    def both(x, xd, tau, d, c):
        built = (ups_built.forward_dynamics(pr.with_friction(pb, viscous=c), x, xd, tau, d),
                 ups_built.actuated_values(pb, x), ups_built.actuation_jacobian(pb, x))
        hand = (ups_pu.forward_dynamics(ph._replace(leg_friction=c), x, xd, tau, d),
                ups_pu.leg_lengths(ph, x), ups_pu.actuation_jacobian(ph, x))
        return built, hand

    built, hand = jax.jit(jax.vmap(both))(x, xd, tau, d, c)
    assert _rel(built[0], hand[0]) < 1e-10
    assert _rel(built[1], hand[1]) < 1e-12
    assert _rel(built[2], hand[2]) < 1e-12


def test_rrc_builder_matches_hand_written():
    rb = pr.build(D.rrc())
    pb, ph = rb.default_params(), rrc.without_friction(rrc.default_params())
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    p = jax.random.uniform(k[0], (N_STATES, 3), minval=-0.07, maxval=0.07)
    th1d = 0.5 * jax.random.normal(k[1], (N_STATES, 3))
    tau = jax.random.normal(k[2], (N_STATES, 3))

    def hand(p, th1d, tau):  # rrc.py's own U-K motion in its own coordinates
        q = rrc.inverse_kinematics(ph, p)
        qd = rrc.passive_rate_map(ph, q) @ th1d
        qdd, _, _ = rrc.uk_dynamics(ph, q, qd, tau, friction=False)
        return qd[6:9], qdd[6:9]

    pd, pdd = jax.jit(jax.vmap(hand))(p, th1d, tau)
    built = jax.jit(jax.vmap(rb.forward_dynamics, (None, 0, 0, 0)))(pb, p, pd, tau)
    assert _rel(built, pdd) < 1e-10
    th1 = jax.jit(jax.vmap(rb.actuated_values, (None, 0)))(pb, p)
    assert _rel(th1, p_to_theta(ph, p)) < 1e-12


@jax.jit
def p_to_theta(ph, p):
    return jax.vmap(lambda v: rrc.inverse_kinematics(ph, v)[0:6:2])(p)


def test_screw_and_uk_routes_agree(ups_built):
    # the U-K route's reduced model (tree + cut constraints, q̇ = T_q ẏ) against the screw route;
    # tests/test_delta.py compares the full U-K plant dynamics
    uk = pr.build(D.ups_pu(), route="uk")
    pb = ups_built.default_params()
    x, xd, tau, d = _ups_states(jax.random.PRNGKey(2), 4)
    both = lambda *a: (ups_built.forward_dynamics(pb, *a), uk.forward_dynamics(pb, *a))
    a_screw, a_red = jax.jit(jax.vmap(both))(x, xd, tau, d)
    assert _rel(a_red, a_screw) < 1e-11


def test_closed_form_ups_sums_match_autodiff_screw_jacobians(ups_built):
    rb, p = ups_built, ups_built.default_params()
    y = jnp.array([0.52, 0.05, -0.04])
    yd = jnp.array([0.1, -0.4, 0.6])
    xi = jnp.array([0.3, -0.1, 0.2, 0.05, 0.02, -0.04])
    closed, generic, Js = jax.jit(lambda y, yd: (rb.mass_bias(p, y, yd), rb.mass_bias_generic(p, y, yd),
                                                 rb.screw_jacobians(p, y)))(y, yd)
    assert _rel(closed[0], generic[0]) < 1e-13 and _rel(closed[1], generic[1]) < 1e-13
    # the 6x6 body screw Jacobians map the platform twist to each leg body's twist:
    # the lower leg's com moves at (e1/l) P v_B (MODELS.md 1, written out here)
    Rp, pp = rb.platform_pose(p, y)
    A = np.asarray(p.legs[0].point[0])
    B = np.asarray(pp + Rp @ p.anchor[0])
    L = B - A
    l = np.linalg.norm(L)
    s = L / l
    vB = np.asarray(xi[3:]) + np.cross(np.asarray(xi[:3]), B - np.asarray(pp))
    v_lower = 0.12 / l * (vB - s * (s @ vB))
    assert np.max(np.abs(np.asarray(Js[0] @ xi)[3:] - v_lower)) < 1e-14


def test_forward_kinematics_round_trip_and_implicit_gradient():
    rb = pr.build(D.stewart())
    p = rb.default_params()
    y = jnp.array([0.02, -0.03, 0.48, 0.04, -0.05, 0.08])
    h = 1e-6
    steps = jnp.concatenate([jnp.zeros((1, 6)), h * jnp.eye(6), -h * jnp.eye(6)])

    @jax.jit
    def run(y):
        l = rb.actuated_values(p, y)
        ys = jax.vmap(lambda dl: rb.forward_kinematics(p, l + dl))(steps)
        return ys, jax.jacfwd(lambda v: rb.forward_kinematics(p, v))(l), rb.actuation_jacobian(p, y)

    ys, J, Jl = run(y)
    assert np.max(np.abs(ys[0] - y)) < 1e-12
    fd = np.asarray((ys[1:7] - ys[7:]) / (2 * h)).T
    assert np.max(np.abs(J - fd)) < 1e-7 * np.max(np.abs(fd))
    assert np.max(np.abs(J @ Jl - np.eye(6))) < 1e-10


def test_bad_descriptions_and_poses_raise(ups_built):
    desc = D.ups_pu()
    with pytest.raises(ValueError, match="actuated joints"):
        leg = desc.legs[0]
        joints = leg.joints[:2] + (leg.joints[2]._replace(actuated=False),)
        pr.build(desc._replace(legs=(leg._replace(joints=joints),) + desc.legs[1:]))
    with pytest.raises(ValueError, match="not on the platform point"):
        pr.build(desc._replace(legs=(desc.legs[0]._replace(anchor=(0.0, 0.0, 0.0)),) + desc.legs[1:]))
    with pytest.raises(ValueError, match="kind must be 'R' or 'P'"):
        bad = desc.legs[0].joints[0]._replace(kind="U")
        pr.build(desc._replace(legs=(desc.legs[0]._replace(joints=(bad,) + desc.legs[0].joints[1:]),) + desc.legs[1:]))
    with pytest.raises(ValueError, match="closed-form IK"):
        pr.build(desc._replace(legs=(desc.legs[0]._replace(ik=None),) + desc.legs[1:]), route="screw")
    p = ups_built.default_params()
    ups_built.check_pose(p, [0.5, 0.05, -0.03])
    with pytest.raises(ValueError, match="outside the workspace"):
        ups_built.check_pose(p, [0.8, 0.0, 0.0])
    tight = pr.build(desc._replace(legs=tuple(
        l._replace(joints=l.joints[:2] + (l.joints[2]._replace(limits=(0.30, 0.50)),)) for l in desc.legs)))
    with pytest.raises(ValueError, match="stroke"):
        tight.check_pose(p, [0.6, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        ups_built.check_pose(p, [0.5, 0.0])


def test_singular_pose_is_refused():
    # a planar 3-RPR-like robot made singular: legs along the platform radius at home
    desc = D.stewart(phi_b=(-12.0, 12.0, 108.0, 132.0, 228.0, 252.0), r_b=0.40)
    rb = pr.build(desc._replace(workspace=None))
    with pytest.raises(ValueError, match="singular"):
        rb.check_pose(rb.default_params(), rb.home_y)


def _doc_example() -> str:
    path = os.path.join(os.path.dirname(__file__), "..", "docs", "robots.md")
    text = open(path).read()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "docs/robots.md has no python example"
    return blocks[0]


def test_docs_your_own_robot_example_runs(capsys):
    scope: dict = {}
    exec(compile(_doc_example(), "docs/robots.md", "exec"), scope)
    out = capsys.readouterr().out
    # the example builds a 3-UPS/PU-like robot, simulates it and differentiates the final
    # height w.r.t. the platform mass; check the printed gradient by central differences
    assert "gradient" in out
    grad = scope["grad"]
    f = scope["final_height"]
    h = 1e-4
    fd = (f(scope["mass"] + h) - f(scope["mass"] - h)) / (2 * h)
    assert abs(float(grad) - float(fd)) < 1e-6 * max(1.0, abs(float(fd)))
    assert float(grad) < 0  # a heavier platform sinks further under the same leg forces
