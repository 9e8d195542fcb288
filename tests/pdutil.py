"""A minimal PD controller used by the simulator and tuner tests (independent of jaxrobot.control)."""
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxrobot.control.base import Controller
from jaxrobot.robots import linear
from jaxrobot.scenarios import Scenario, harmonic_disturbance, sinusoid_reference
from jaxrobot.sim import SimConfig
from tuning.problem import Batch, Problem

DT = 0.01


class PDGains(NamedTuple):
    kp: jnp.ndarray
    kd: jnp.ndarray


def _pd_step(gains, state, obs, model_fn, dt):
    e, ed = obs.y - obs.ref.y, obs.yd - obs.ref.yd
    u = -gains.kp * e - gains.kd * ed
    return u, state, {"s": ed + e}


PD = Controller(init=lambda gains, obs, model_fn: (), step=_pd_step)


def zero_reference(n=1):
    return sinusoid_reference(np.zeros(n), np.zeros(n), np.ones(n), np.zeros(n))


X0 = jnp.array([[1.0, 0.0], [0.0, 1.0], [-0.6, 0.8], [0.4, -1.0]])


def linear_problem(horizon=8.0, base=PDGains(jnp.array([3.0]), jnp.array([1.0]))):
    params = linear.default_params(n=1)
    sc = Scenario(linear.plant, params, params, X0[0], zero_reference(1), None,
                  SimConfig(dt=DT, horizon=horizon))
    return Problem(sc, PD, base, {"kp": "positive", "kd": "positive"}, linear.scale_inertia, jnp.zeros(1))


def linear_batch(x0=X0):
    params = linear.default_params(n=1)
    B = x0.shape[0]
    pp = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), params)
    dist = harmonic_disturbance(jnp.zeros((B, 1, 1)), jnp.ones((B, 1, 1)), jnp.zeros((B, 1, 1)))
    return Batch(pp, x0, dist, None, jnp.ones(B))
