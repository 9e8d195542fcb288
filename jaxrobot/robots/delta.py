"""Delta robot, 3-RUU (RL5-1450 without wrist, MODELS.md §5.2), built by :mod:`jaxrobot.robots.parallel`.

Controlled coordinates ``P = (x, y, z)`` (platform centre, m), actuated arm
angles ``q`` (from the base plane, positive downwards), torques ``u`` (N·m)
about the arm axes. Screw route (closed-form R–U–S limb IK)::

    M(P) P̈ + h(P, Ṗ) = J(P)ᵀ (u − f(q̇)) + d,   J = ∂q/∂P,
    f(q̇) = c q̇ + f_c tanh(q̇ / v_s)   (joint friction, 0 in the reference parameters)

The reference parameters carry the 1 kg payload (a point mass at P);
:func:`without_payload` removes it (scenario D's controller model).
``SPEC.inverse_kinematics(params, P)`` gives the arm angles.

Scenario D is the Adept cycle: P from ``(−0.1525, 0, −0.925)`` up 25 mm, across
305 mm, down 25 mm and back, each segment a rest-to-rest quintic
(:func:`quintic_path_reference`), 0.15 / 0.50 / 0.15 s, two cycles (3.2 s).
"""
from __future__ import annotations

from typing import Optional

import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

from jaxrobot import scenarios as sc
from jaxrobot import sim as sim_lib
from jaxrobot.control import hclsmc as hclsmc_lib
from jaxrobot.control import registry
from jaxrobot.control.base import Reference
from jaxrobot.robots import descriptions, parallel
from jaxrobot.robots.spec import RobotSpec
from jaxrobot.sim import SimConfig

DESCRIPTION = descriptions.delta()
ROBOT = parallel.build(DESCRIPTION)
plant = ROBOT.plant()
ACTUATOR_LIMIT = (100.0,) * 3  # N·m per arm (MODELS.md §5.2)
EFFORT_BUDGET = (80.0,) * 3  # design peak-torque budget of the default gains
_PAYLOAD = 1  # index of the payload among the platform-chain bodies (descriptions.delta)


def default_params():
    """Reference parameters of MODELS.md §5.2 (payload on, no joint friction)."""
    return ROBOT.default_params()


def scale_inertia(params, factor):
    return parallel.scale_inertia(params, factor)


def without_payload(params):
    """The same robot with the payload's mass set to 0."""
    plat = params.platform
    return params._replace(platform=plat._replace(mass=plat.mass.at[_PAYLOAD].set(0.0)))


# --------------------------------------------------------------------------
# Piecewise quintic path (rest-to-rest segments).


def _quintic_eval(waypoints, breaks, t):
    """y(t) on segment k: ``W_k + (W_{k+1} − W_k) s(τ)``, ``s = 10τ³ − 15τ⁴ + 6τ⁵``, ``τ = (t − t_k)/T_k``."""
    K = breaks.shape[0] - 1
    k = jnp.clip(jnp.searchsorted(breaks, t, side="right") - 1, 0, K - 1)
    T = breaks[k + 1] - breaks[k]
    tau = jnp.clip((t - breaks[k]) / T, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    sd = 30.0 * tau**2 * (1.0 - tau) ** 2 / T
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2
    inside = (t >= breaks[0]) & (t <= breaks[-1])
    dW = waypoints[k + 1] - waypoints[k]
    return Reference(y=waypoints[k] + dW * s, yd=jnp.where(inside, dW * sd, 0.0), ydd=jnp.where(inside, dW * sdd, 0.0))


def quintic_path_reference(waypoints, durations) -> Partial:
    """Reference through ``waypoints`` (K+1, n), rest-to-rest quintic segments of ``durations`` (K,);
    holds the last waypoint after the end."""
    W = jnp.asarray(waypoints, dtype=float)
    breaks = jnp.concatenate([jnp.zeros(1), jnp.cumsum(jnp.asarray(durations, dtype=float))])
    if W.ndim != 2 or W.shape[0] != breaks.shape[0]:
        raise ValueError(f"need K+1 waypoints for K durations, got {W.shape} and {breaks.shape[0] - 1}")
    return Partial(_quintic_eval, W, breaks)


def adept_cycle(start=(-0.1525, 0.0, -0.925), rise=0.025, across=0.305, t_up=0.15, t_across=0.50,
                cycles: int = 2):
    """Waypoints (6·cycles + 1, 3) and durations of the Adept cycle (up, across, down, and back)."""
    a = np.asarray(start, float)
    b = a + [0.0, 0.0, rise]
    c = b + [across, 0.0, 0.0]
    d = a + [across, 0.0, 0.0]
    one = [a, b, c, d, c, b]
    W = np.array(one * cycles + [a])
    T = np.array([t_up, t_across, t_up, t_up, t_across, t_up] * cycles)
    return W, T


def _sim_config(dt, substeps, horizon, remat, actuator) -> SimConfig:
    kw = dict(dt=dt, substeps=substeps, horizon=horizon, remat=remat)
    if "actuator" in SimConfig._fields:
        kw["actuator"] = actuator
    return SimConfig(**kw)


def scenario_d(
    dt: float = 1e-3,
    substeps: int = 1,
    start=(-0.1525, 0.0, -0.925),
    rise: float = 0.025,
    across: float = 0.305,
    t_up: float = 0.15,
    t_across: float = 0.50,
    cycles: int = 2,
    coulomb: float = 1.0,
    v_s: float = 0.01,
    viscous: float = 0.5,
    model_scale: float = 0.9,
    horizon: Optional[float] = None,
    remat: Optional[str] = None,
    actuator="default",
) -> sc.Scenario:
    """Scenario D of MODELS.md §5.2 (Adept cycle, 3.2 s): joint friction
    ``−(1.0 tanh(q̇/0.01) + 0.5 q̇)`` N·m on each arm and the 1 kg payload, both
    unknown to the controller (its model: masses × 0.9, no payload); initial state
    on the path at rest. ``actuator``: "default" (±100 N·m where the simulator
    models drives) or None."""
    nominal = default_params()
    plant_params = parallel.with_friction(nominal, viscous=viscous, coulomb=coulomb, v_s=v_s)
    model_params = scale_inertia(without_payload(nominal), model_scale)
    W, T = adept_cycle(start, rise, across, t_up, t_across, cycles)
    horizon = float(np.sum(T)) if horizon is None else horizon
    drive = getattr(sim_lib, "Actuator", None)
    drive = (None if drive is None else drive(limit=ACTUATOR_LIMIT)) if actuator == "default" else actuator
    return sc.Scenario(
        plant=plant,
        plant_params=plant_params,
        model_params=model_params,
        state0=plant.init_state(plant_params, jnp.asarray(W[0]), jnp.zeros(3)),
        reference=quintic_path_reference(W, T),
        disturbance=None,
        config=_sim_config(dt, substeps, round(horizon / dt) * dt, remat, drive),
    )


# Default gains (rules of docs/default_gains.md: peak torque ≤ the 80 N·m budget,
# every linear rate ≤ 200 rad/s); measurements in docs/robots.md.
_HOME_INERTIA = (0.9 * 5.41, 0.9 * 5.41, 0.9 * 10.17)  # 0.9 × diag M at (0, 0, −0.925) without the 1 kg payload


def _hcl_gains():
    return registry.hclsmc_design(omega=50.0, rho=200.0, k1=4.0, k2=1.0, beta=0.5, p=1.0)


def _hcl_observer_gains():
    obs = registry.observer_design(L=200.0, c=800.0, k1o=5.0)
    return hclsmc_lib.HCLSMCObserverGains(**_hcl_gains()._asdict(), **obs)


DEFAULT_GAINS = {
    "hclsmc_observer": _hcl_observer_gains,
    "hclsmc": _hcl_gains,
    "ctc": lambda: registry.ctc_design(80.0),
    "pd_ff": lambda: registry.pd_ff_design(80.0, _HOME_INERTIA),
    "stsmc": lambda: registry.stsmc_design(lam=50.0, C=100.0),
}

_spec_kwargs = dict(
    name="delta",
    description="Delta 3-RUU (RL5-1450 without wrist, MODELS.md 5.2), built from a description",
    scenarios={"D": scenario_d},
    actuators=("arm 1", "arm 2", "arm 3"),
    actuator_unit="N·m",
    actuator_limit=ACTUATOR_LIMIT,
    # scenario D has no external disturbance; robustness batches add this force [N] on P
    disturbance_amplitude=(5.0, 5.0, 5.0),
    initial_error=0.002,
    noise_std=(1e-5, 1e-3),
    error_scale=1.0,
    effort_scale=20.0,  # holding torque ≈ 20 N·m per arm
    gains=DEFAULT_GAINS,
    **{**parallel.spec_fields(ROBOT), "default_params": default_params, "scale_inertia": scale_inertia},
)
if "effort_budget" in RobotSpec._fields:
    _spec_kwargs["effort_budget"] = EFFORT_BUDGET
SPEC = RobotSpec(**_spec_kwargs)
