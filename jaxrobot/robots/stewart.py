"""Stewart–Gough platform, 6-UPS (MODELS.md §5.1), built by :mod:`jaxrobot.robots.parallel`.

Coordinates ``x = (p_x, p_y, p_z, φ, θ, ψ)``, ``R = Rz(ψ) Ry(θ) Rx(φ)``; six UPS
legs, actuated leg forces ``u`` (N) along the legs; the dynamics are the
builder's screw route (closed-form leg IK, body screw Jacobians from the
platform twist, inertial wrenches, virtual work)::

    M(x) ẍ + h(x, ẋ) = J(x)ᵀ (u − c l̇) + d,   J = ∂l/∂x (6, 6),   l̇ = J ẋ

with viscous leg friction ``c = params.viscous`` (0 in the reference
parameters; scenario S adds 10 N·s/m). ``SPEC.inverse_kinematics(params, x)``
gives the six leg lengths, ``SPEC.forward_dynamics(params, x, ẋ, u, d=None)`` ẍ.
"""
from __future__ import annotations

from typing import Optional

import jax.numpy as jnp
import numpy as np

from jaxrobot import scenarios as sc
from jaxrobot import sim as sim_lib
from jaxrobot.control import hclsmc as hclsmc_lib
from jaxrobot.control import registry
from jaxrobot.robots import descriptions, parallel
from jaxrobot.robots.spec import RobotSpec
from jaxrobot.sim import SimConfig

DESCRIPTION = descriptions.stewart()
ROBOT = parallel.build(DESCRIPTION)
plant = ROBOT.plant()
HOME = tuple(float(v) for v in ROBOT.home_y)  # (0, 0, 0.45, 0, 0, 0)
ACTUATOR_LIMIT = (150.0,) * 6  # N per leg (MODELS.md §5.1)
EFFORT_BUDGET = (120.0,) * 6  # design peak-force budget of the default gains (as for the 3UPS/PU)


def default_params():
    """Reference parameters of MODELS.md §5.1 (no leg friction)."""
    return ROBOT.default_params()


def scale_inertia(params, factor):
    return parallel.scale_inertia(params, factor)


def _sim_config(dt, substeps, horizon, remat, actuator) -> SimConfig:
    kw = dict(dt=dt, substeps=substeps, horizon=horizon, remat=remat)
    if "actuator" in SimConfig._fields:  # drives in the loop (sim.Actuator) where the simulator has them
        kw["actuator"] = actuator
    return SimConfig(**kw)


def _drive():
    act = getattr(sim_lib, "Actuator", None)
    return None if act is None else act(limit=ACTUATOR_LIMIT)


def scenario_s(
    horizon: float = 6.0,
    dt: float = 1e-3,
    substeps: int = 1,
    x0_offset=(0.005, -0.005, 0.01, 0.02, -0.02, 0.0),
    ref_offset=(0.0, -0.03, 0.45, 0.0, 0.0, 0.0),
    ref_amplitude=(0.03, 0.03, 0.02, 0.05, 0.05, 0.08),
    ref_omega=(np.pi, np.pi, 2 * np.pi, np.pi, np.pi, np.pi / 2),
    ref_phase=(0.0, np.pi / 2, 0.0, 0.0, np.pi / 3, 0.0),
    dist_amplitude=(5.0, 5.0, 10.0, 0.5, 0.5, 0.3),
    dist_omega=(2 * np.pi, 2 * np.pi, 3 * np.pi, 2 * np.pi, 2 * np.pi, np.pi),
    dist_phase=(0.0, np.pi / 2, 0.0, 0.0, np.pi / 2, 0.0),
    leg_friction: float = 10.0,
    model_scale: float = 0.9,
    remat: Optional[str] = None,
    actuator="default",
) -> sc.Scenario:
    """Scenario S of MODELS.md §5.1: 6 s at 1 kHz, initial error, unknown platform
    disturbance d(t) and −10 l̇ leg friction, controller model with masses × 0.9.

    ``actuator``: the drives ("default": ±150 N per leg where the simulator models
    drives; None: ideal).
    """
    nominal = default_params()
    plant_params = parallel.with_friction(nominal, viscous=leg_friction)
    model_params = scale_inertia(nominal, model_scale)
    x0 = jnp.asarray(HOME, dtype=float) + jnp.asarray(x0_offset, dtype=float)
    return sc.Scenario(
        plant=plant,
        plant_params=plant_params,
        model_params=model_params,
        state0=plant.init_state(plant_params, x0, jnp.zeros(6)),
        reference=sc.sinusoid_reference(ref_offset, ref_amplitude, ref_omega, ref_phase),
        disturbance=sc.harmonic_disturbance(dist_amplitude, dist_omega, dist_phase),
        config=_sim_config(dt, substeps, horizon, remat, _drive() if actuator == "default" else actuator),
    )


# Default gains, designed under the rules of docs/default_gains.md (peak leg force
# ≤ the 120 N budget over scenario S, every linear rate ≤ 0.2/dt = 200 rad/s);
# the measurements behind them are in docs/robots.md.
_T, _A = 3, 3  # translations, angles
_HOME_INERTIA = tuple(0.9 * m for m in (6.98, 6.98, 7.44, 0.191, 0.191, 0.330))  # 0.9 × diag M(home)


def _six(a, b):
    return (a,) * _T + (b,) * _A


def _hcl_gains():
    return registry.hclsmc_design(omega=_six(30.0, 40.0), rho=_six(200.0, 200.0), k1=_six(4.0, 30.0),
                                  k2=_six(1.0, 1.0), beta=_six(0.5, 0.5), p=1.0)


def _hcl_observer_gains():
    obs = registry.observer_design(L=_six(200.0, 200.0), c=_six(800.0, 800.0), k1o=_six(5.0, 20.0),
                                   k2o=_six(1.0, 1.0), beta_o=_six(1.0, 1.0))
    return hclsmc_lib.HCLSMCObserverGains(**_hcl_gains()._asdict(), **obs)


DEFAULT_GAINS = {
    "hclsmc_observer": _hcl_observer_gains,
    "hclsmc": _hcl_gains,
    "ctc": lambda: registry.ctc_design(_six(40.0, 55.0)),
    "pd_ff": lambda: registry.pd_ff_design(_six(40.0, 55.0), _HOME_INERTIA),
    "stsmc": lambda: registry.stsmc_design(lam=_six(50.0, 80.0), C=(10.0, 10.0, 30.0, 40.0, 40.0, 40.0)),
}

_spec_kwargs = dict(
    name="stewart",
    description="Stewart-Gough 6-UPS platform (MODELS.md 5.1), built from a description",
    scenarios={"S": scenario_s},
    actuators=tuple(f"leg {i + 1}" for i in range(6)),
    actuator_unit="N",
    actuator_limit=ACTUATOR_LIMIT,
    disturbance_amplitude=(5.0, 5.0, 10.0, 0.5, 0.5, 0.3),  # scenario S's d [N, N·m]
    initial_error=0.005,
    noise_std=(1e-4, 1e-3),
    error_scale=1.0,
    effort_scale=30.0,  # holding force ≈ 15 N per leg
    gains=DEFAULT_GAINS,
    **{**parallel.spec_fields(ROBOT), "default_params": default_params, "scale_inertia": scale_inertia},
)
if "effort_budget" in RobotSpec._fields:
    _spec_kwargs["effort_budget"] = EFFORT_BUDGET
SPEC = RobotSpec(**_spec_kwargs)
