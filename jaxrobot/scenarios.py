"""Reference signals, disturbances, the scenario type and batch samplers.

Signals are ``jax.tree_util.Partial`` objects: callables ``t -> value`` whose
parameters are pytree leaves. They can be passed through ``jit`` (the function
is static, so no recompilation when only the numbers change) and batched with
``vmap`` (a batch of disturbances is one Partial with a leading axis on its
leaves).

The reference scenarios of MODELS.md §4 live with their robots
(``jaxrobot.robots.get(name).scenario()``; scenario U in ``robots/ups_pu.py``,
scenario R in ``robots/rrc.py``), every number a keyword argument. Samplers draw batches of disturbances, mass mismatches,
initial errors and measurement noise from an explicit ``jax.random`` key.
"""
from __future__ import annotations

import functools
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

from jaxrobot.control.base import Reference
from jaxrobot.plant import Plant
from jaxrobot.sim import SimConfig

Array = Any


# --------------------------------------------------------------------------
# Signals.


def _sinusoid_eval(offset, amplitude, omega, phase, t):
    arg = omega * t + phase
    return Reference(
        y=offset + amplitude * jnp.sin(arg),
        yd=amplitude * omega * jnp.cos(arg),
        ydd=-amplitude * omega**2 * jnp.sin(arg),
    )


def sinusoid_reference(offset, amplitude, omega, phase) -> Partial:
    """``y_d(t) = offset + amplitude ⊙ sin(ω t + phase)`` with exact derivatives; each arg (n,)."""
    args = [jnp.asarray(a, dtype=float) for a in (offset, amplitude, omega, phase)]
    args = jnp.broadcast_arrays(*args)
    return Partial(_sinusoid_eval, *args)


def _harmonic_eval(amplitude, omega, phase, t):
    return jnp.sum(amplitude * jnp.sin(omega * t + phase), axis=0)


def harmonic_disturbance(amplitude, omega, phase) -> Partial:
    """``d(t) = Σ_k a_k ⊙ sin(ω_k t + φ_k)``; args (K, n) (or (n,) for K = 1)."""
    args = [jnp.atleast_2d(jnp.asarray(a, dtype=float)) for a in (amplitude, omega, phase)]
    args = jnp.broadcast_arrays(*args)
    return Partial(_harmonic_eval, *args)


def _mapped_eval(fn, params, inner, t):
    """y(t) = fn(params, p(t)) with derivatives by forward-mode autodiff."""

    def y_of(tau):
        return fn(params, inner(tau).y)

    def yd_of(tau):
        return jax.jvp(y_of, (tau,), (jnp.ones_like(tau),))

    (y, yd), (_, ydd) = jax.jvp(yd_of, (t,), (jnp.ones_like(t),))
    return Reference(y=y, yd=yd, ydd=ydd)


def mapped_reference(fn, params, inner: Partial) -> Partial:
    """Reference ``y_d(t) = fn(params, inner(t).y)`` (e.g. joint angles from a
    Cartesian path through inverse kinematics), derivatives by ``jax.jvp``.

    ``fn`` must be a module-level function (it is part of the static tree
    structure; a fresh lambda per call would recompile).
    """
    return Partial(_mapped_evaluator(fn), params, inner)


@functools.lru_cache(maxsize=None)
def _mapped_evaluator(fn):
    # One static callable per ``fn``, so that jit caches across scenarios.
    return functools.partial(_mapped_eval, fn)


# --------------------------------------------------------------------------
# Scenarios.


class Scenario(NamedTuple):
    """Everything :func:`jaxrobot.sim.simulate` needs apart from the controller."""

    plant: Plant  # static
    plant_params: Any  # true robot (with unmodelled friction)
    model_params: Any  # the controller's nominal model
    state0: Array
    reference: Partial
    disturbance: Optional[Partial]
    config: SimConfig  # static


def run(scenario: Scenario, controller, gains, **overrides):
    """``simulate`` the scenario under ``controller`` (fields overridable by keyword)."""
    from jaxrobot.sim import simulate

    sc = scenario._replace(**overrides)
    return simulate(sc.plant, controller, gains, sc.plant_params, sc.model_params, sc.state0,
                    sc.reference, sc.disturbance, sc.config)


# --------------------------------------------------------------------------
# Batch samplers.


class Perturbation(NamedTuple):
    """One sample of what differs from the nominal scenario (batched: leading axis B)."""

    dist_amplitude: Array  # (K, n) disturbance amplitudes
    dist_omega: Array  # (K, n) angular frequencies [rad/s]
    dist_phase: Array  # (K, n) phases [rad]
    mass_scale: Array  # () true-plant inertia factor (1 = nominal)
    initial_error: Array  # (n,) offset added to the initial controlled coordinates
    noise_std: Array  # (2, n) measurement-noise std on (y, ẏ)


class SamplerConfig(NamedTuple):
    """Ranges of the random perturbations (static)."""

    amplitude_scale: tuple = (0.0, 2.0)  # × the nominal disturbance amplitude
    omega_range: tuple = (0.5 * np.pi, 4.0 * np.pi)  # [rad/s]
    mismatch: float = 0.2  # true inertia × U(1 − m, 1 + m)
    initial_error: Any = 0.0  # half-width of U(−a, a) per coordinate (scalar or (n,))
    noise_std: Any = 0.0  # (2, n) or scalar
    harmonics: int = 1


def sample_perturbations(key: Array, n_samples: int, nominal_amplitude: Array, cfg: SamplerConfig = SamplerConfig()) -> Perturbation:
    """Draw ``n_samples`` perturbations; ``nominal_amplitude`` is (n,)."""
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    amp0 = jnp.atleast_1d(jnp.asarray(nominal_amplitude, dtype=float))
    n, K = amp0.shape[0], int(cfg.harmonics)
    k_amp, k_om, k_ph, k_m, k_e = jax.random.split(key, 5)
    shape = (n_samples, K, n)
    amp = amp0 * jax.random.uniform(k_amp, shape, minval=cfg.amplitude_scale[0], maxval=cfg.amplitude_scale[1]) / K
    omega = jax.random.uniform(k_om, shape, minval=cfg.omega_range[0], maxval=cfg.omega_range[1])
    phase = jax.random.uniform(k_ph, shape, minval=0.0, maxval=2 * np.pi)
    mass = jax.random.uniform(k_m, (n_samples,), minval=1.0 - cfg.mismatch, maxval=1.0 + cfg.mismatch)
    half = jnp.broadcast_to(jnp.asarray(cfg.initial_error, dtype=float), (n,))
    err = jax.random.uniform(k_e, (n_samples, n), minval=-1.0, maxval=1.0) * half
    noise = jnp.broadcast_to(jnp.asarray(cfg.noise_std, dtype=float), (n_samples, 2, n))
    return Perturbation(amp, omega, phase, mass, err, noise)


def perturbed_inputs(scenario: Scenario, scale_inertia, pert: Perturbation, key: Array):
    """Turn ONE perturbation into simulate() inputs: (plant_params, state0, disturbance, noise).

    ``scale_inertia(params, factor)`` is the robot's inertia-scaling function.
    Vmap this together with the simulation over a batch of perturbations and keys.
    """
    pp = scale_inertia(scenario.plant_params, pert.mass_scale)
    y0, yd0 = scenario.plant.output(scenario.plant_params, scenario.state0)
    state0 = scenario.plant.init_state(pp, y0 + pert.initial_error, yd0)
    dist = harmonic_disturbance(pert.dist_amplitude, pert.dist_omega, pert.dist_phase)
    n_steps = scenario.config.n_steps
    noise = jax.random.normal(key, (n_steps, 2, y0.shape[0])) * pert.noise_std
    return pp, state0, dist, noise
