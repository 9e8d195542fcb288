"""Reference signals, disturbances, the two reference scenarios and batch samplers.

Signals are ``jax.tree_util.Partial`` objects: callables ``t -> value`` whose
parameters are pytree leaves. They can be passed through ``jit`` (the function
is static, so no recompilation when only the numbers change) and batched with
``vmap`` (a batch of disturbances is one Partial with a leading axis on its
leaves).

Scenario U (3UPS/PU) and scenario R (3-RRC) are MODELS.md §4; every number is
a keyword argument. Samplers draw batches of disturbances, mass mismatches,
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


def scenario_u(
    horizon: float = 4.0,
    dt: float = 1e-3,
    substeps: int = 1,
    x0=(0.48, 0.05, 0.10),
    ref_offset=(0.50, 0.0, 0.0),
    ref_amplitude=(0.04, 0.15, 0.15),
    ref_omega=np.pi,
    ref_phase=(0.0, 0.0, np.pi / 2),
    dist_amplitude=(2.0, 0.1, 0.1),
    dist_omega=2 * np.pi,
    dist_phase=(0.0, 1.0, np.pi / 2),
    leg_friction: float = 5.0,
    model_scale: float = 0.9,
    remat: Optional[str] = None,
) -> Scenario:
    """Scenario U of MODELS.md §4 (3UPS/PU, 4 s, initial error, unknown
    disturbance and leg friction, controller model with masses × 0.9)."""
    from jaxrobot.robots import ups_pu

    nominal = ups_pu.default_params()
    plant_params = nominal._replace(leg_friction=jnp.asarray(leg_friction, dtype=float))
    model_params = ups_pu.scale_inertia(nominal._replace(leg_friction=jnp.asarray(0.0)), model_scale)
    x0 = jnp.asarray(x0, dtype=float)
    return Scenario(
        plant=ups_pu.plant,
        plant_params=plant_params,
        model_params=model_params,
        state0=ups_pu.plant.init_state(plant_params, x0, jnp.zeros(3)),
        reference=sinusoid_reference(ref_offset, ref_amplitude, ref_omega, ref_phase),
        disturbance=harmonic_disturbance(dist_amplitude, dist_omega, dist_phase),
        config=SimConfig(dt=dt, substeps=substeps, horizon=horizon, remat=remat),
    )


def _rrc_actuated_angles(params, p):
    from jaxrobot.robots import rrc

    return rrc.inverse_kinematics(params, p)[jnp.array([0, 2, 4])]


def scenario_r(
    horizon: float = 5.0,
    dt: float = 1e-3,
    substeps: int = 1,
    p_offset=(0.0, -0.04, 0.0),
    p_amplitude=(0.04, 0.04, 0.03),
    p_omega=(np.pi, np.pi, 2 * np.pi),
    p_phase=(0.0, np.pi / 2, 0.0),
    p0=(0.0, 0.0, 0.0),
    friction: bool = True,
    model_scale: float = 1.0,
    remat: Optional[str] = None,
) -> Scenario:
    """Scenario R of MODELS.md §4 (3-RRC, 5 s, C-joint friction unknown to the
    controller, reference θ1_d(t) from the inverse kinematics of p_d(t))."""
    from jaxrobot.robots import rrc

    nominal = rrc.default_params()
    plant_params = nominal if friction else rrc.without_friction(nominal)
    model_params = rrc.scale_inertia(rrc.without_friction(nominal), model_scale)
    path = sinusoid_reference(p_offset, p_amplitude, p_omega, p_phase)
    q0 = rrc.inverse_kinematics(plant_params, jnp.asarray(p0, dtype=float))
    theta0 = q0[jnp.array([0, 2, 4])]
    return Scenario(
        plant=rrc.plant,
        plant_params=plant_params,
        model_params=model_params,
        state0=rrc.plant.init_state(plant_params, theta0, jnp.zeros(3)),
        reference=mapped_reference(_rrc_actuated_angles, plant_params, path),
        disturbance=None,
        config=SimConfig(dt=dt, substeps=substeps, horizon=horizon, remat=remat),
    )


SCENARIOS = {"ups_pu": scenario_u, "rrc": scenario_r}


def get_scenario(robot: str, **kwargs) -> Scenario:
    """The reference scenario of a robot by name (``"ups_pu"`` or ``"rrc"``)."""
    if robot not in SCENARIOS:
        raise ValueError(f"unknown robot {robot!r}; known: {sorted(SCENARIOS)}")
    return SCENARIOS[robot](**kwargs)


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
