"""Controller protocol and the small numerical helpers every law shares.

A controller is a pair of pure functions, in the style of
``optax.GradientTransformation``::

    state       = controller.init(gains, obs, model_fn)
    u, state, info = controller.step(gains, state, obs, model_fn, dt)

``gains`` is a NamedTuple of arrays (so ``jax.grad`` and optax see them),
``obs`` an :class:`Observation`, ``model_fn(y, yd) -> ControlModel`` the
*nominal* model (a controller never sees the true plant or disturbance), ``dt``
the control period (a Python float). ``info`` is a dict of arrays with the same
keys and shapes at every step; the simulator records it (``"s"`` the sliding
variable, ``"F"`` the generalized force, ``"d_hat"`` an observer estimate, ...).
``validate(gains)`` raises ``ValueError`` naming a bad gain; it needs concrete
values, so call it outside ``jit``.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

Array = Any


class Reference(NamedTuple):
    """Desired controlled coordinates and their first two derivatives, each (n,)."""

    y: Array
    yd: Array
    ydd: Array


class Observation(NamedTuple):
    """What a controller measures at one control instant."""

    t: Array  # () time
    y: Array  # (n,) measured controlled coordinates
    yd: Array  # (n,) measured rates
    ref: Reference
    # The drive's side (jaxrobot.sim, "Actuators in the loop"); None when no simulator fills them in.
    u_applied: Any = None  # (n_u,) input the plant received over the last period (zeros at t_0)
    saturated: Any = None  # (n_u,) bool: the drive limited the last demand (limit or slew): anti-windup


class Controller(NamedTuple):
    init: Callable[..., Any]
    step: Callable[..., tuple[Array, Any, dict]]
    validate: Callable[[Any], None] = lambda gains: None


def integration_gate(obs: Observation, dtype=float) -> Array:
    """Conditional-integration (anti-windup) factor: 0 if the drive limited the last demand, else 1.

    Integrating controllers multiply their integrator increment by it, so an
    integral term (or an adaptive law) does not wind up while the actuator
    cannot deliver what was asked. ``obs.saturated`` is None outside the
    simulator: always 1. The flag refers to the previous period (the
    controller cannot know the drive's limit), a one-step lag.
    """
    if obs.saturated is None:
        return jnp.ones((), dtype)
    return 1.0 - jnp.any(obs.saturated).astype(dtype)


# --------------------------------------------------------------------------
# Gradient-safe elementary functions.


def safe_abs(x: Array, eps: float = 0.0) -> Array:
    """|x| whose derivative at 0 is 0 instead of undefined."""
    return jnp.where(x == 0, 0.0, jnp.abs(x)) if eps == 0 else jnp.sqrt(x * x + eps * eps)


def abs_pow(x: Array, r: Array) -> Array:
    """``|x|^r`` with a finite value *and gradient* at ``x = 0`` for any ``r > 0``.

    Double-``where`` trick: the power is evaluated at a safe point where x == 0,
    so neither the primal nor the cotangent of the unselected branch is inf/NaN.
    For ``r < 1`` the true derivative at 0 is infinite; we return the
    subgradient 0 there, which is what a sampled-data controller sees anyway.
    """
    zero = x == 0
    ax = jnp.abs(jnp.where(zero, 1.0, x))
    return jnp.where(zero, 0.0, ax**r)


def sig_pow(x: Array, r: Array) -> Array:
    """Signed power ``x^[r] = |x|^r sign(x)`` (gradient-safe at 0)."""
    return abs_pow(x, r) * jnp.sign(x)


def sign(x: Array, eps: float | None = None) -> Array:
    """Exact ``sign(x)`` when ``eps`` is None, otherwise the smooth ``tanh(x/eps)``.

    The exact sign reproduces the papers; the smoothed one gives useful
    gradients for tuning. ``eps`` is static (a Python float).
    """
    if eps is None:
        return jnp.sign(x)
    return jnp.tanh(x / eps)


def check_positive(gains: Any, names: tuple[str, ...] | None = None, shape: tuple | None = None) -> None:
    """Raise ``ValueError`` naming the first gain that is not finite and > 0.

    ``gains`` is a NamedTuple; ``names`` restricts the check (default: all
    fields); ``shape`` (optional) is the required shape of each checked gain.
    """
    fields = names if names is not None else gains._fields
    for name in fields:
        value = np.asarray(getattr(gains, name))
        if shape is not None and value.shape != tuple(shape):
            raise ValueError(f"gain {name!r} must have shape {tuple(shape)}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"gain {name!r} must be finite, got {value}")
        if np.any(value <= 0):
            raise ValueError(f"gain {name!r} must be positive, got {value}")


def check_vector_gains(gains: Any) -> None:
    """All gains positive vectors (n,) of one length (that of the first field); ``ValueError`` otherwise."""
    first = gains._fields[0]
    shape = np.shape(getattr(gains, first))
    if len(shape) != 1:
        raise ValueError(f"gain {first!r} must be a vector (n,), got shape {shape}")
    check_positive(gains, shape=shape)


def check_gain_length(gains: Any, y: Array) -> None:
    """At trace time: the per-coordinate gains must match the plant's n coordinates."""
    first = gains._fields[0]
    if np.shape(getattr(gains, first)) != np.shape(y):
        raise ValueError(f"gain {first!r} has shape {np.shape(getattr(gains, first))}, "
                         f"the plant has n={np.shape(y)[0]} coordinates")
