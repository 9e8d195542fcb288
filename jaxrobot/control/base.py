"""Controller protocol and the small numerical helpers every law shares.

A controller is a triple of pure functions, in the style of
``optax.GradientTransformation`` (a NamedTuple of functions; the gains and
the state are pytrees passed in and out, never hidden)::

    controller.validate(gains)                       # outside jit: ValueError naming a bad gain
    state          = controller.init(gains, obs0, model_fn)
    u, state, info = controller.step(gains, state, obs, model_fn, dt)

Shapes (n controlled coordinates, n_u = n inputs): ``obs.y``, ``obs.yd`` and
the reference are (n,), ``u`` is (n_u,). ``model_fn(y, yd) -> ControlModel``
is the *nominal* model ``M(y) ÿ + h(y, ẏ) = B(y) u`` (a controller never sees
the true plant or the disturbance). Every law here computes a generalized
force ``F`` in the controlled coordinates and realises it as ``u = B⁻¹ F``.

``info`` (:class:`ControlInfo`) is a dict of arrays with the same keys and
shapes at every step; the simulator stacks it along time (``traj.info["s"]``
is (N, n)). A dict, not a NamedTuple, so that consumers can test for optional
keys (``"k_hat" in traj.info``).

Each factory (``ctc()``, ``hclsmc()``, ...) takes static options (Python
values: ``sign_eps``, ``observer``, ...) and returns a :class:`Controller`;
its docstring gives the law and the meaning and unit of each gain.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol, TypedDict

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


ModelFn = Callable[[Array, Array], Any]  # (y, ẏ) -> jaxrobot.plant.ControlModel, the nominal model


class ControlInfo(TypedDict):
    """What every controller reports at each step (a dict; each entry (n,)).

    s: the law's sliding variable (or, for CTC / PD+FF, the PD surface of its
      docstring), in the units of ẏ (e.g. m/s, rad/s) — NN-TSMC's terminal
      surface is in the units of y.
    F: the generalized force the law demands, ``F = B u`` [N, N·m in the
      controlled coordinates].
    d_hat: the law's estimate of the unmodelled generalized force (observer,
      RBF network), zeros if it has none [units of F].
    """

    s: Array
    F: Array
    d_hat: Array


class ControllerInitFn(Protocol):
    def __call__(self, gains: Any, obs: Observation, model_fn: ModelFn) -> Any:
        """The controller state at the first control instant.

        Args:
          gains: the gain NamedTuple (arrays; traced under ``jit``/``grad``).
          obs: the first :class:`Observation` (``t = 0``).
          model_fn: the nominal model ``(y, ẏ) -> ControlModel``.

        Returns:
          The initial state: a pytree (``()`` for a memoryless law) with the
          structure, shapes and dtypes of every later state (it is the carry of
          the simulator's ``lax.scan``). May raise ``ValueError`` at trace time
          when the gains do not match ``obs.y``'s length.
        """


class ControllerStepFn(Protocol):
    def __call__(self, gains: Any, state: Any, obs: Observation, model_fn: ModelFn,
                 dt: float) -> tuple[Array, Any, dict]:
        """One control instant: the input held over ``[t, t + dt)`` and the next state.

        Args:
          gains: the gain NamedTuple.
          state: the state returned by ``init`` or by the previous ``step``.
          obs: the :class:`Observation` at this instant (measured ``y``, ``ẏ``,
            the reference, and — inside the simulator — the input the drive
            applied over the last period).
          model_fn: the nominal model ``(y, ẏ) -> ControlModel``.
          dt: the control period [s], a static Python float.

        Returns:
          ``(u, new_state, info)``: the demanded input ``u`` (n_u,) in the
          actuators' units, the new state (same structure as ``state``) and a
          :class:`ControlInfo` dict (same keys and shapes at every step).
        """


class ValidateFn(Protocol):
    def __call__(self, gains: Any) -> None:
        """Check concrete gains; call outside ``jit``.

        Args:
          gains: the gain NamedTuple, with concrete (numpy or jax) values.

        Raises:
          ValueError: naming the first gain that is non-finite, out of range or
            mis-shaped.
        """


def _no_validation(gains: Any) -> None:
    del gains


class Controller(NamedTuple):
    """A controller: pure functions over gain and state pytrees (optax style).

    Attributes:
      init: :class:`ControllerInitFn` ``(gains, obs, model_fn) -> state``, the
        state at the first control instant.
      step: :class:`ControllerStepFn` ``(gains, state, obs, model_fn, dt) ->
        (u, new_state, info)``, one control instant.
      validate: :class:`ValidateFn` ``(gains) -> None``, raises ``ValueError``
        naming a bad gain (needs concrete values: call it outside ``jit``); the
        default accepts everything.
    """

    init: ControllerInitFn
    step: ControllerStepFn
    validate: ValidateFn = _no_validation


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


def stateless_init(gains: Any, obs: Observation, model_fn: ModelFn) -> tuple:
    """``init`` of a memoryless law: checks the gains' length against ``obs.y`` (trace time); state ``()``."""
    del model_fn
    check_gain_length(gains, obs.y)
    return ()


def check_gain_length(gains: Any, y: Array) -> None:
    """At trace time: the per-coordinate gains must match the plant's n coordinates."""
    first = gains._fields[0]
    if np.shape(getattr(gains, first)) != np.shape(y):
        raise ValueError(f"gain {first!r} has shape {np.shape(getattr(gains, first))}, "
                         f"the plant has n={np.shape(y)[0]} coordinates")
