"""A minimal PD controller used by the simulator and tuner tests (independent of jaxrobot.control)."""
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxrobot.control.base import Controller
from jaxrobot.scenarios import sinusoid_reference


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
