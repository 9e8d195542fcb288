"""Compiled-once functions of the four built robots, shared by the builder's test files.

A built robot's dynamics is a deep autodiff graph whose XLA compile (seconds) dwarfs
its run time, so every test that needs consistent states or a short free motion goes
through the two functions here, each compiled once per robot and process:

- :func:`states` — at a batch of poses (y, ẏ) with inputs (u, d): the full coordinates
  q and rates q̇ (what the peers need), ÿ, the actuator forces ``u_still`` of ÿ = 0
  (d = 0; the holding forces where ẏ = 0), the actuated values l, the actuation
  Jacobian J, the kinetic and potential energies T, V and the loop-closure residual
  ``max |φ(q)|``;
  a batch is padded to ``BATCH`` (one compiled shape), a longer one taken ``BATCH`` at a time;
- :func:`free_motion` — RK4 of the screw-route state (y, ẏ) under leg forces
  ``u = u_bias − k (l − l0)`` (constant forces plus linear springs on the actuated
  joints: conservative), in chunks of ``CHUNK`` steps, every state kept;
- :func:`invariants` — along such a trajectory (by :func:`states`): the mechanical
  energy ``E = T + V − u_biasᵀ l + ½ k |l − l0|²``, T, and the loop-closure residual.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxrobot.sim import rk4_step_rolled

BATCH = 128
CHUNK = 20
# XLA's backend at optimisation level 0 halves these functions' compile time (the cost
# of a test) and triples their run time (milliseconds); the arithmetic is the same IEEE
# float64, so the tolerances are unaffected.
FAST = dict(compiler_options={"xla_backend_optimization_level": 0})
NAMES = ("ups_pu_built", "rrc_built", "stewart", "delta")


@functools.cache
def robot(name: str):
    """(Robot, Description) of a built robot."""
    from jaxrobot.robots import descriptions as D
    from jaxrobot.robots import parallel as pr

    if name == "stewart":
        from jaxrobot.robots import stewart

        return stewart.ROBOT, stewart.DESCRIPTION
    if name == "delta":
        from jaxrobot.robots import delta

        return delta.ROBOT, delta.DESCRIPTION
    desc = {"ups_pu_built": D.ups_pu, "rrc_built": D.rrc}[name]()
    return pr.build(desc), desc


@functools.cache
def _states_fn(name: str):
    R, _ = robot(name)

    def one(p, y, yd, u, d):
        q = R.full_coordinates(p, y)
        z = jnp.zeros_like(y)
        # u_still: the actuator forces of ÿ = 0 at (y, ẏ) without d (the holding forces where ẏ = 0);
        # at the same (y, ẏ) as ÿ, so XLA shares the control model between the two
        T, V = R.energy(p, y, yd)
        return dict(q=q, qd=R.rate_map(p, q) @ yd, a=R.forward_dynamics(p, y, yd, u, d),
                    u_still=R.inverse_dynamics(p, y, yd, z), l=R.actuated_values(p, y),
                    J=R.actuation_jacobian(p, y), T=T, V=V,
                    residual=jnp.max(jnp.abs(R.constraint_residual(p, q))))

    return jax.jit(jax.vmap(one, (None, 0, 0, 0, 0)), **FAST)


def states(name: str, params, y, yd, u, d=None) -> dict:
    """NumPy dict (see the module docstring) of a batch (k, n) of states (any k: BATCH at a time)."""
    y, yd, u = (np.atleast_2d(np.asarray(v, float)) for v in (y, yd, u))
    d = np.zeros_like(y) if d is None else np.atleast_2d(np.asarray(d, float))
    k = len(y)
    if k > BATCH:
        parts = [states(name, params, y[i:i + BATCH], yd[i:i + BATCH], u[i:i + BATCH], d[i:i + BATCH])
                 for i in range(0, k, BATCH)]
        return {key: np.concatenate([q[key] for q in parts]) for key in parts[0]}
    pad = lambda v: np.concatenate([v, np.repeat(v[:1], BATCH - k, 0)])
    out = _states_fn(name)(params, *(jnp.asarray(pad(v)) for v in (y, yd, u, d)))
    return {key: np.asarray(v)[:k] for key, v in out.items()}


@functools.cache
def _chunk_fn(name: str):
    R, _ = robot(name)
    n = R.n

    @functools.partial(jax.jit, **FAST)
    def run(p, s, u_bias, k, l0, h):
        force = lambda y: u_bias - k * (R.actuated_values(p, y) - l0)
        f = lambda t, s: jnp.concatenate([s[n:], R.forward_dynamics(p, s[:n], s[n:], force(s[:n]))])

        def step(s, _):
            s = rk4_step_rolled(f, s, 0.0, h)
            return s, s

        return jax.lax.scan(step, s, None, length=CHUNK)

    return run


def free_motion(name: str, params, y0, yd0, u_bias, k: float, l0, h: float, steps: int):
    """``(s_N, trajectory (steps + 1, 2n))`` of ``steps`` RK4 steps (a multiple of CHUNK) from (y0, ẏ0)."""
    if steps % CHUNK:
        raise ValueError(f"steps must be a multiple of {CHUNK}, got {steps}")
    run = _chunk_fn(name)
    s = jnp.concatenate([jnp.asarray(y0, float), jnp.asarray(yd0, float)])
    args = tuple(jnp.asarray(v, float) for v in (u_bias, k, l0, h))
    out = [np.asarray(s)[None]]
    for _ in range(steps // CHUNK):
        s, traj = run(params, s, *args)
        out.append(np.asarray(traj))
    return np.asarray(s), np.concatenate(out)


def invariants(name: str, params, traj, u_bias, k: float, l0):
    """Along a trajectory (m, 2n) of :func:`free_motion`: the mechanical energy
    ``T + V − u_biasᵀ l + ½ k |l − l0|²``, the kinetic energy T and the loop-closure residual
    ``max |φ(q(y))|`` (each (m,))."""
    n = robot(name)[0].n
    traj = np.asarray(traj)
    st = states(name, params, traj[:, :n], traj[:, n:], np.zeros((len(traj), n)))
    l = st["l"]
    E = st["T"] + st["V"] - l @ np.asarray(u_bias) + 0.5 * k * np.sum((l - np.asarray(l0)) ** 2, -1)
    return E, st["T"], st["residual"]


def rel(a, b) -> float:
    """max |a − b| / max |b|."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))
