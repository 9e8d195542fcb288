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

from typing import Callable, NamedTuple

import jax.numpy as jnp

from jaxrobot.control import ctc as ctc_lib
from jaxrobot.control import fsmc as fsmc_lib
from jaxrobot.control import hclsmc as hclsmc_lib
from jaxrobot.control import nn_tsmc as nn_tsmc_lib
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
    tunable: tuple = ()  # gains the tuner moves by default (empty: all of them)


def _float_dtype():
    return jnp.result_type(float)  # float64 under x64, float32 otherwise (no warning)


def _v(x):
    """A per-coordinate gain (3,): one value for all coordinates, or one per coordinate."""
    return jnp.broadcast_to(jnp.asarray(x, dtype=_float_dtype()), (3,))


def _s(x):
    return jnp.asarray(x, dtype=_float_dtype())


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
# Design helpers: gains from the quantities a control engineer chooses.


def ctc_design(omega) -> ctc_lib.CTCGains:
    """Critically damped error poles at −ω: ``K_p = ω²``, ``K_d = 2ω``."""
    w = _v(omega)
    return ctc_lib.CTCGains(kp=w * w, kd=2.0 * w)


def pd_ff_design(omega, inertia) -> pd_ff_lib.PDFFGains:
    """``K_p = m ω²``, ``K_d = 2 m ω`` with ``m`` the (nominal) diagonal inertia."""
    w = _v(omega)
    m = _v(inertia)
    return pd_ff_lib.PDFFGains(kp=m * w * w, kd=2.0 * m * w)


def hclsmc_design(omega, rho, k1, k2=1.0, beta=0.5, p=1.0) -> hclsmc_lib.HCLSMCGains:
    """Surface with a double pole at −ω (``Λ1 = 2ω``, ``Λ2 = ω²``), reaching slope ``R'(0) = k1 α = ρ``."""
    w = _v(omega)
    k1 = _v(k1)
    return hclsmc_lib.HCLSMCGains(lam1=2.0 * w, lam2=w * w, k1=k1, alpha=_v(rho) / k1, k2=_v(k2),
                                  beta=_v(beta), p=_s(p))


def observer_design(L, c, k1o, k2o=1.0, beta_o=1.0, p_o=1.0) -> dict:
    """Observer bandwidth L and injection slope ``U'(0) = k1o αo = c`` (choose ``c ≥ 4L``)."""
    k1o = _v(k1o)
    return dict(L=_v(L), k1o=k1o, alpha_o=_v(c) / k1o, k2o=_v(k2o), beta_o=_v(beta_o), p_o=_s(p_o))


def stsmc_design(lam, C) -> stsmc_lib.STSMCGains:
    """Levant's rule for a perturbation with ``|δ̇| ≤ C``: ``k_a = 1.5 √C``, ``k_b = 1.1 C``."""
    lam = _v(lam)
    C = _v(C)
    return stsmc_lib.STSMCGains(lam=lam, k_a=1.5 * jnp.sqrt(C), k_b=1.1 * C)


def fsmc_design(lam, K_f, a, b) -> fsmc_lib.FSMCGains:
    """Boundary-layer slopes ``a = K_f/φ_s`` [1/s] and ``b = K_f/φ_d`` (< 1, see fsmc.py)."""
    lam = _v(lam)
    K_f = _v(K_f)
    return fsmc_lib.FSMCGains(lam=lam, K_f=K_f, phi_s=K_f / a, phi_d=K_f / b)


# --------------------------------------------------------------------------
# Scenario U (3UPS/PU) defaults.

UPS_PU_NOTES = """\
Scenario U (MODELS.md §4: 4 s, 1 kHz control, RK4 with 2 sub-steps, masses × 0.9
in the model, d(t) and 5 N·s/m leg friction unknown). The nominal inertia along
the reference is M ≈ diag(6.35 kg, 0.038, 0.038 kg·m²) (nearly constant), so the
lumped acceleration disturbance is δ ≈ (1 m/s² mostly from the 10 % gravity
mismatch, ≈ 3–6 rad/s² from d and friction) with |δ̇| ≈ (2–5, 20–40).

Every controller was hand-tuned by coarse grid search (4–6 candidates per round,
2–3 rounds, best stable-stage max error first, then convergence time) under the
SAME limits:
  1. peak leg force over the whole run ≤ ≈ 120 N (static load ≈ 21 N per leg).
     The initial error e(0) = (−0.02, 0.05, −0.05), ė(0) = −ẏ_d(0) makes the
     t = 0 demand the binding case for every law with a proportional term;
  2. every linear rate (error poles ω or λ, reaching slope k1·α, boundary-layer
     slope K_f/φ_s, observer bandwidth L) ≤ 200 rad/s, i.e. ≤ 0.2/dt;
  3. the laws are used as specified (exact sign in STSMC, as in the seed).
z and the two angles get separate rates, because z carries 98 % of the inertia.

  ctc      ω = (34, 58, 58) rad/s. Peak force grows like ω² (from e(0)):
           ω = (40, 60) already gives 142 N, (34, 58) gives 119 N.
  pd_ff    the same ω with m = 0.9·diag M(home) = (5.72, 0.0344, 0.0339).
  hclsmc   ω = (30, 50, 50), ρ = k1 α = 200 /s (the cap), k1 = (4, 30, 30)
           (> |δ| with margin, so the settled band atanh(|δ|/k1)/α is small),
           k2 = 1, β = 0.5, p = 1. A bigger far-field term (k2 = 5, β = 1) only
           raised the peak force (546 N); ρ = 40 → 100 → 200 cut the error
           4×; ω is limited by the force budget as for CTC.
  hclsmc_observer  the same controller, L = 200 /s (the cap; L = 50 → 200 cut
           the error 4×), c = k1o αo = 800 ≥ 4L, k1o = (5, 20, 20),
           k2o = βo = po = 1 (c = 1600 changed nothing).
  stsmc    λ = (50, 100, 100), C = (5, 40, 40) → k_a = 1.5√C, k_b = 1.1 C.
           C = (2, 20) failed to hold z; C = (20, 100) converged faster
           (0.37 s vs 0.63 s) but tripled the input's total variation.
  fsmc     λ = (100, 200, 200), K_f = (20, 80, 80), a = K_f/φ_s = 200 /s,
           b = K_f/φ_d = 0.2. The error is ≈ δ/(a λ): both rates sit at the
           cap; K_f only sets the reaching speed (10→20 halved it, peak 94 N).

Measured on scenario U with these defaults (float64, dt = 1 ms, 2 RK4 sub-steps;
1 sub-step gives the same digits). Stable stage = t ≥ 2 s; t(1e-3) = time after
which |e|∞ stays below 1e-3; TV = total variation of u per second (per leg):

  controller        max|e| z, α, β [m, rad]   t(1e-3)  max|s|     peak|u|  TV [N/s]
  hclsmc_observer   4.8e-7  1.3e-6  1.3e-6    0.40 s   6.0e-4     121 N    6.5 2.8 4.9
  hclsmc            1.9e-5  4.4e-5  4.3e-5    0.51 s   2.2e-2     121 N    6.5 2.8 4.9
  ctc               1.5e-3  1.2e-3  1.3e-3    never    7.4e-2     119 N    6.5 2.8 5.0
  pd_ff             1.5e-3  1.2e-3  1.3e-3    never    7.5e-2     119 N    6.5 2.8 5.0
  fsmc              8.5e-5  1.0e-4  1.1e-4    0.15 s   2.2e-2      94 N    6.5 2.8 4.9
  stsmc             8.9e-8  4.5e-7  4.3e-7    0.63 s   1.1e-4      43 N   12.4 10.9 11.4

The smooth laws put ≈ 1e-8 of the energy of u̇ above 50 Hz, STSMC 0.8 (the
sign switching of its integral term: small but real chattering). Without
measurement noise, the exact-sign STSMC is the most accurate law here; with the
seed's ranking in mind, note that it is also the one that relies most on clean
rate measurements.
"""

_HOME_INERTIA = (0.9 * 6.35, 0.9 * 0.0382, 0.9 * 0.0377)  # 0.9 × diag M at x = (0.5, 0, 0.15)


def _hcl_ups():
    return hclsmc_design(omega=(30.0, 50.0, 50.0), rho=200.0, k1=(4.0, 30.0, 30.0), k2=1.0, beta=0.5, p=1.0)


def _hcl_obs_ups():
    obs = observer_design(L=200.0, c=800.0, k1o=(5.0, 20.0, 20.0))
    return hclsmc_lib.HCLSMCObserverGains(**_hcl_ups()._asdict(), **obs)


def _ctc_ups():
    return ctc_design((34.0, 58.0, 58.0))


def _pd_ff_ups():
    return pd_ff_design((34.0, 58.0, 58.0), _HOME_INERTIA)


def _stsmc_ups():
    return stsmc_design(lam=(50.0, 100.0, 100.0), C=(5.0, 40.0, 40.0))


def _fsmc_ups():
    return fsmc_design(lam=(100.0, 200.0, 200.0), K_f=(20.0, 80.0, 80.0), a=200.0, b=0.2)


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


# --------------------------------------------------------------------------
# 3-RRC (scenario R) entries: NN-TSMC and NTSMC (seed 001), and a CTC baseline.
# How the NN-TSMC defaults were chosen: see the "Tuning" notes in nn_tsmc.py.


def _ctc_rrc():
    # ω = 20 rad/s: M_r ≈ 0.16 kg·m², the unknown friction ≈ 0.6 N·m ≈ 4 rad/s²
    # leaves ≈ 4/ω² ≈ 0.01 rad (measured 0.012 rad in the stable stage).
    return ctc_design(20.0)


# the RBF centres live in normalised input units and the initial weights are
# signed: generous intervals keep the tuner's sigmoid map centred on them
_NN_TSMC_CONSTRAINTS = _all_positive(nn_tsmc_lib.NNTSMCGains, ratio=interval(1.0, 2.0),
                                     centres=interval(-3.0, 3.0), w0=interval(-100.0, 100.0))

CONTROLLERS["nn_tsmc"] = Entry(
    factory=lambda sign_eps=None: nn_tsmc_lib.nn_tsmc(sign_eps=sign_eps),
    gains_type=nn_tsmc_lib.NNTSMCGains,
    defaults={"rrc": nn_tsmc_lib.default_gains, "generic": nn_tsmc_lib.generic_gains},
    constraints=_NN_TSMC_CONSTRAINTS,
    description="RBF-network nonsingular terminal SMC, adaptive weights and switching gain (seed 001)",
    # The learning loop is stable in a narrow region (nn_tsmc.py, "Tuning"): moving the
    # centres, input scales and initial weights together with the rates made the
    # default tuning run diverge, so by default the tuner moves the rates and widths.
    tunable=("gamma", "gamma_k", "gamma_w", "k0", "ratio", "sigma", "widths"),
)
CONTROLLERS["ntsmc"] = Entry(
    factory=lambda sign_eps=None: nn_tsmc_lib.ntsmc(sign_eps=sign_eps),
    gains_type=nn_tsmc_lib.NNTSMCGains,
    defaults={"rrc": nn_tsmc_lib.ntsmc_default_gains, "generic": nn_tsmc_lib.generic_gains},
    constraints=_NN_TSMC_CONSTRAINTS,
    description="nonsingular terminal SMC, fixed switching gain K̂(0), no network",
    tunable=("gamma", "k0", "ratio"),
)
CONTROLLERS["ctc"] = CONTROLLERS["ctc"]._replace(defaults={**CONTROLLERS["ctc"].defaults, "rrc": _ctc_rrc})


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


def default_tunable(name: str) -> tuple[str, ...]:
    """The gains the tuner moves by default for controller ``name``."""
    entry = _entry(name)
    return tuple(entry.tunable) or tuple(entry.gains_type._fields)


def constraints(name: str) -> dict:
    """``{gain: ("positive",) | ("interval", lo, hi)}`` for controller ``name``."""
    return dict(_entry(name).constraints)


def gains_type(name: str) -> type:
    return _entry(name).gains_type
