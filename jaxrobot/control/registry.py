"""Registry of controllers: factories, gain types, default gains, gain constraints.

``CONTROLLERS`` maps a name to an :class:`Entry`; :func:`make`,
:func:`default_gains`, :func:`gain_names` and :func:`constraints` look names up
and raise ``ValueError`` naming an unknown controller or robot. A new
controller is one more entry (:func:`register`), e.g.::

    register("nn_tsmc", Entry(factory=nn_tsmc.nn_tsmc, gains_type=nn_tsmc.Gains,
                              defaults={"rrc": rrc_gains, "generic": generic_gains},
                              constraints={...}))

Default gains exist per robot: ``"generic"`` (unit-mass double integrators,
bandwidth ≈ 10 rad/s, used by the tests on the linear plant) and ``"ups_pu"``
(scenario U of MODELS.md §4). A robot that some entry knows but this
controller has no defaults for falls back to ``"generic"``.

Constraints tell the tuner how to map unconstrained parameters to gains:
``("positive",)`` (e.g. softplus) or ``("interval", lo, hi)`` (e.g. a scaled
sigmoid), one per gain field; they hold element-wise.

How the scenario-U defaults were chosen
---------------------------------------
See :data:`UPS_PU_NOTES` (kept next to the numbers so they stay in sync).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from jaxrobot.control import ctc as ctc_lib
from jaxrobot.control import fsmc as fsmc_lib
from jaxrobot.control import hclsmc as hclsmc_lib
from jaxrobot.control import pd_ff as pd_ff_lib
from jaxrobot.control import stsmc as stsmc_lib
from jaxrobot.control.base import Controller

POSITIVE = ("positive",)


def interval(lo: float, hi: float) -> tuple:
    return ("interval", float(lo), float(hi))


class Entry(NamedTuple):
    """One registered controller."""

    factory: Callable[..., Controller]  # factory(sign_eps=None) -> Controller
    gains_type: type  # NamedTuple of the gains
    defaults: dict  # robot name -> zero-argument function returning gains
    constraints: dict  # gain name -> ("positive",) | ("interval", lo, hi)
    description: str = ""


def _v(*x):
    """A per-coordinate gain: one value for all coordinates, or one per coordinate."""
    return jnp.broadcast_to(jnp.asarray(x if len(x) > 1 else x[0], dtype=float), (3,))


def _s(x):
    return jnp.asarray(x, dtype=float)


# --------------------------------------------------------------------------
# Generic defaults: unit inertia, error bandwidth ω = 10 rad/s.


def _hcl_generic():
    return hclsmc_lib.HCLSMCGains(lam1=_v(20.0), lam2=_v(100.0), k1=_v(10.0), alpha=_v(2.0),
                                  k2=_v(1.0), beta=_v(0.5), p=_s(1.0))


def _obs_generic():
    # L = 50 /s, c = k1o·αo = 400 ≥ 4L (real poles, slow one ≈ −59 /s)
    return dict(L=_v(50.0), k1o=_v(10.0), alpha_o=_v(40.0), k2o=_v(1.0), beta_o=_v(1.0), p_o=_s(1.0))


def _hcl_obs_generic():
    return hclsmc_lib.HCLSMCObserverGains(**_hcl_generic()._asdict(), **_obs_generic())


def _ctc_generic():
    return ctc_lib.CTCGains(kp=_v(100.0), kd=_v(20.0))


def _pd_ff_generic():
    return pd_ff_lib.PDFFGains(kp=_v(100.0), kd=_v(20.0))


def _stsmc_generic():
    # Levant's rule for |δ̇| ≤ C = 10: k_a = 1.5√C, k_b = 1.1 C
    return stsmc_lib.STSMCGains(lam=_v(10.0), k_a=_v(4.7), k_b=_v(11.0))


def _fsmc_generic():
    # near the surface u_f ≈ K_f (s/φ_s + ṡ/φ_d): rate K_f/φ_s = 10 /s, K_f/φ_d = 0.2 < 1
    return fsmc_lib.FSMCGains(lam=_v(10.0), K_f=_v(10.0), phi_s=_v(1.0), phi_d=_v(50.0))


# --------------------------------------------------------------------------
# Scenario U (3UPS/PU) defaults.

UPS_PU_NOTES = """(filled in after tuning on scenario U)"""


def _hcl_ups():
    return _hcl_generic()


def _hcl_obs_ups():
    return _hcl_obs_generic()


def _ctc_ups():
    return _ctc_generic()


def _pd_ff_ups():
    return _pd_ff_generic()


def _stsmc_ups():
    return _stsmc_generic()


def _fsmc_ups():
    return _fsmc_generic()


# --------------------------------------------------------------------------

_P_RANGE = interval(0.0, 3.0)  # power of |s| in the hyperbolic laws: > 0, kept moderate for the tuner


def _all_positive(gains_type, **special):
    return {name: special.get(name, POSITIVE) for name in gains_type._fields}


CONTROLLERS: dict[str, Entry] = {
    "hclsmc_observer": Entry(
        factory=lambda sign_eps=None: hclsmc_lib.hclsmc(observer=True, sign_eps=sign_eps),
        gains_type=hclsmc_lib.HCLSMCObserverGains,
        defaults={"generic": _hcl_obs_generic, "ups_pu": _hcl_obs_ups},
        constraints=_all_positive(hclsmc_lib.HCLSMCObserverGains, p=_P_RANGE, p_o=_P_RANGE),
        description="HCLSMC + HCL sliding-mode disturbance observer (seed 000)",
    ),
    "hclsmc": Entry(
        factory=lambda sign_eps=None: hclsmc_lib.hclsmc(observer=False, sign_eps=sign_eps),
        gains_type=hclsmc_lib.HCLSMCGains,
        defaults={"generic": _hcl_generic, "ups_pu": _hcl_ups},
        constraints=_all_positive(hclsmc_lib.HCLSMCGains, p=_P_RANGE),
        description="HCLSMC without observer",
    ),
    "ctc": Entry(
        factory=ctc_lib.ctc,
        gains_type=ctc_lib.CTCGains,
        defaults={"generic": _ctc_generic, "ups_pu": _ctc_ups},
        constraints=_all_positive(ctc_lib.CTCGains),
        description="computed-torque control",
    ),
    "pd_ff": Entry(
        factory=pd_ff_lib.pd_ff,
        gains_type=pd_ff_lib.PDFFGains,
        defaults={"generic": _pd_ff_generic, "ups_pu": _pd_ff_ups},
        constraints=_all_positive(pd_ff_lib.PDFFGains),
        description="PD + model feedforward on the reference",
    ),
    "fsmc": Entry(
        factory=fsmc_lib.fsmc,
        gains_type=fsmc_lib.FSMCGains,
        defaults={"generic": _fsmc_generic, "ups_pu": _fsmc_ups},
        constraints=_all_positive(fsmc_lib.FSMCGains),
        description="fuzzy sliding-mode control (zero-order Takagi-Sugeno)",
    ),
    "stsmc": Entry(
        factory=stsmc_lib.stsmc,
        gains_type=stsmc_lib.STSMCGains,
        defaults={"generic": _stsmc_generic, "ups_pu": _stsmc_ups},
        constraints=_all_positive(stsmc_lib.STSMCGains),
        description="super-twisting sliding-mode control",
    ),
}


def register(name: str, entry: Entry, overwrite: bool = False) -> None:
    """Add a controller; ``ValueError`` if the name is taken (unless ``overwrite``) or the entry is inconsistent."""
    if name in CONTROLLERS and not overwrite:
        raise ValueError(f"controller {name!r} is already registered")
    fields = tuple(entry.gains_type._fields)
    if set(entry.constraints) != set(fields):
        raise ValueError(f"constraints of {name!r} must name exactly the gains {fields}, got {tuple(entry.constraints)}")
    for gain, spec in entry.constraints.items():
        if not (spec == POSITIVE or (len(spec) == 3 and spec[0] == "interval" and spec[1] < spec[2])):
            raise ValueError(f"constraint of gain {gain!r} of {name!r} must be ('positive',) or ('interval', lo, hi), got {spec!r}")
    if not entry.defaults:
        raise ValueError(f"controller {name!r} needs default gains for at least one robot")
    CONTROLLERS[name] = entry


def _entry(name: str) -> Entry:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {list(CONTROLLERS)}")
    return CONTROLLERS[name]


def robots() -> tuple[str, ...]:
    """Robot names that some controller has default gains for (always includes "generic")."""
    names = {"generic"}
    for entry in CONTROLLERS.values():
        names.update(entry.defaults)
    return tuple(sorted(names))


def make(name: str, sign_eps: float | None = None) -> Controller:
    """The controller ``name``; ``sign_eps`` smooths ``sign`` as ``tanh(s/eps)`` where it appears."""
    return _entry(name).factory(sign_eps=sign_eps)


def default_gains(name: str, robot: str = "generic"):
    """Default gains of controller ``name`` for ``robot`` (falls back to "generic")."""
    entry = _entry(name)
    if robot not in robots():
        raise ValueError(f"unknown robot {robot!r}; known: {list(robots())}")
    builder = entry.defaults.get(robot, entry.defaults.get("generic"))
    if builder is None:
        raise ValueError(f"controller {name!r} has no default gains for robot {robot!r} (has: {list(entry.defaults)})")
    return builder()


def gain_names(name: str) -> tuple[str, ...]:
    """Field names of the gains of controller ``name``, in order."""
    return tuple(_entry(name).gains_type._fields)


def constraints(name: str) -> dict:
    """``{gain: ("positive",) | ("interval", lo, hi)}`` for controller ``name``."""
    return dict(_entry(name).constraints)


def gains_type(name: str) -> type:
    return _entry(name).gains_type
