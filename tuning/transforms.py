"""What the tuner moves: design variables with hard bounds, mapped to gains.

The tuner does not move gains directly. It moves the quantities a control
engineer chooses (error poles, reaching slope, observer bandwidth, ...),
each with the bounds of the hand tuning's design rules, and maps them to the
controller's gains (:class:`DesignMap`). So the tuned and the hand-tuned gains
obey the SAME rules: every linear rate — error poles ω or λ, reaching slope
``k1·α``, boundary-layer slope ``K_f/φ_s``, observer bandwidth ``L`` — is at
most ``RATE_CAP_PER_DT / dt`` (0.2/dt = 200 rad/s at 1 kHz,
docs/default_gains.md). The peak-force budget cannot be a bound on a gain; the
objective penalises its maximum over time (:mod:`tuning.objective`).

Each variable ``v`` has a :class:`Var` — ``("log", lo, hi)``: ``v = v₀·e^θ``, a
multiplicative, scale-free step around the starting value ``v₀`` (0 < lo);
``("lin", lo, hi)``: ``v = v₀ + θ`` — and θ is kept inside the box by
projection after every optimiser step (:func:`project`; projected gradient
descent), so a gain that starts ON a bound (the hand-tuned reaching slope and
observer bandwidth sit at the cap) keeps a live gradient pointing inwards.
:func:`to_gains` also clips, so the bounds hold for any θ. θ = 0 reproduces the
starting gains exactly.

Controllers without a design map (and the tests' toy problems) use a plain
dict of per-gain constraints: ``"positive"`` (log, (0, ∞)), ``("interval", lo,
hi)`` (lin, open interval shrunk by 1e-9 of its width) or ``"real"``. Gains or
variables not listed as tunable are frozen: they are not in the parameter
pytree, so no optimiser can move them.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import jax.numpy as jnp
import numpy as np

Array = Any
RATE_CAP_PER_DT = 0.2  # every linear rate ≤ 0.2/dt (the hand tuning's rule)
EULER_MARGIN = 0.5  # observer injection slope ≤ 0.5 × the explicit-Euler limit 2·substeps/dt


class Var(NamedTuple):
    """One design variable: ``kind`` "log" or "lin", bounds (scalars or per element), meaning."""

    kind: str
    lo: Any
    hi: Any
    doc: str = ""


class DesignMap(NamedTuple):
    """Design variables of a controller and their map to its gains.

    variables: name -> :class:`Var`.
    from_gains(gains) -> {name: value}: the design values of given gains (jnp).
    to_gains(values, base) -> gains: the gains of design values; variables not
      in ``values`` take their value in ``base``; gains outside the map keep ``base``'s.
    default_tunable: variables tuned when the user names none.
    """

    variables: Mapping[str, Var]
    from_gains: Callable[[Any], dict]
    to_gains: Callable[[dict, Any], Any]
    default_tunable: tuple = ()


def _kind(spec) -> str:
    return spec if isinstance(spec, str) else spec[0]


def _per_gain_map(base_gains: Any, constraints: Mapping[str, Any]) -> DesignMap:
    """The map of a plain ``{gain: constraint}`` dict: each gain is its own variable."""
    variables = {}
    for name in base_gains._fields:
        spec = constraints.get(name, "real")
        kind = _kind(spec)
        if kind == "positive":
            variables[name] = Var("log", 0.0, math.inf)
        elif kind == "interval":
            lo, hi = float(spec[1]), float(spec[2])
            eps = 1e-9 * (hi - lo)
            variables[name] = Var("lin", lo + eps, hi - eps)
        elif kind == "real":
            variables[name] = Var("lin", -math.inf, math.inf)
        else:
            raise ValueError(f"unknown constraint {spec!r} for gain {name!r}")
    return DesignMap(
        variables=variables,
        from_gains=lambda g: {k: getattr(g, k) for k in variables if getattr(g, k) is not None},
        to_gains=lambda values, base: base._replace(**values),
    )


def as_map(base_gains: Any, constraints) -> DesignMap:
    """``constraints`` as a :class:`DesignMap` (a DesignMap passes through)."""
    return constraints if isinstance(constraints, DesignMap) else _per_gain_map(base_gains, constraints)


def _theta_box(var: Var, v0: Array) -> tuple[Array, Array]:
    v0 = jnp.asarray(v0, dtype=float)
    lo, hi = jnp.broadcast_to(jnp.asarray(var.lo, float), v0.shape), jnp.broadcast_to(jnp.asarray(var.hi, float), v0.shape)
    if var.kind == "log":
        safe = jnp.where(v0 > 0, v0, 1.0)
        return (jnp.where(lo > 0, jnp.log(jnp.where(lo > 0, lo, 1.0) / safe), -jnp.inf),
                jnp.where(jnp.isfinite(hi), jnp.log(jnp.where(jnp.isfinite(hi), hi, 1.0) / safe), jnp.inf))
    return lo - v0, hi - v0


def check_tunable(base_gains: Any, tunable: Sequence[str], constraints) -> None:
    """Raise ``ValueError`` naming an unknown variable or a starting value outside its bounds."""
    dmap = as_map(base_gains, constraints)
    values = dmap.from_gains(base_gains)
    if not tunable:
        raise ValueError("nothing to tune: the list of tunable variables is empty")
    for name in tunable:
        if name not in dmap.variables:
            raise ValueError(f"unknown gain {name!r}; this controller's tunable design variables are "
                             f"{list(dmap.variables)}")
        var = dmap.variables[name]
        v = np.asarray(values[name], dtype=float)
        lo, hi = np.asarray(var.lo, float), np.asarray(var.hi, float)
        if var.kind == "log" and np.any(v <= 0):
            raise ValueError(f"gain {name!r} must start positive, got {v}")
        tol = 1e-9 * np.maximum(1.0, np.abs(v))
        if np.any(v < lo - tol) or np.any(v > hi + tol):
            raise ValueError(f"{name!r} must start inside its bounds [{var.lo}, {var.hi}], got {v}")


def init_params(base_gains: Any, tunable: Sequence[str], constraints) -> dict:
    """Unconstrained parameters θ (a dict of zero arrays) that reproduce ``base_gains``."""
    check_tunable(base_gains, tunable, constraints)
    values = as_map(base_gains, constraints).from_gains(base_gains)
    return {name: jnp.zeros_like(jnp.asarray(values[name], dtype=float)) for name in tunable}


def design_values(theta: Mapping[str, Array], base_gains: Any, constraints) -> dict:
    """The design variables' values (all of them; untuned ones from ``base_gains``), bounds applied."""
    dmap = as_map(base_gains, constraints)
    v0 = dmap.from_gains(base_gains)
    out = dict(v0)
    for name, th in theta.items():
        var = dmap.variables[name]
        base = jnp.asarray(v0[name], dtype=th.dtype)
        lo, hi = _theta_box(var, base)
        th = jnp.clip(th, lo, hi)
        out[name] = base * jnp.exp(th) if var.kind == "log" else base + th
    return out


def to_gains(theta: Mapping[str, Array], base_gains: Any, constraints) -> Any:
    """The gains pytree for parameters θ (frozen gains taken from ``base_gains``)."""
    dmap = as_map(base_gains, constraints)
    values = design_values(theta, base_gains, constraints)
    return dmap.to_gains({k: values[k] for k in theta}, base_gains)


def project(theta: Mapping[str, Array], base_gains: Any, constraints) -> dict:
    """θ clipped into its box (the projection step after each optimiser update)."""
    dmap = as_map(base_gains, constraints)
    v0 = dmap.from_gains(base_gains)
    out = {}
    for name, th in theta.items():
        lo, hi = _theta_box(dmap.variables[name], jnp.asarray(v0[name], dtype=th.dtype))
        out[name] = jnp.clip(th, lo, hi)
    return out


def bound_margins(gains: Any, base_gains: Any, constraints) -> dict:
    """For each bounded design variable of ``gains``: value, bounds and the margin to the nearest
    upper bound as a fraction (``1 − v/hi``, 0 = on the bound), for the run's report."""
    dmap = as_map(base_gains, constraints)
    values = dmap.from_gains(gains)
    out = {}
    for name, var in dmap.variables.items():
        if name not in values:
            continue
        v = np.asarray(values[name], dtype=float)
        hi = np.broadcast_to(np.asarray(var.hi, float), v.shape)
        lo = np.broadcast_to(np.asarray(var.lo, float), v.shape)
        entry = dict(value=v.tolist() if v.size <= 12 else f"{v.size} values",
                     lo=lo.tolist() if lo.size <= 12 else float(lo.min()),
                     hi=hi.tolist() if hi.size <= 12 else float(hi.max()), doc=var.doc)
        if np.all(np.isfinite(hi)):
            entry["min_margin_to_upper_bound"] = float(np.min(1.0 - v / hi)) if np.all(hi > 0) else float(np.min(hi - v))
        out[name] = entry
    return out


# --------------------------------------------------------------------------
# Design maps of the registered controllers.


def _vec(x) -> Array:
    return jnp.asarray(x, dtype=float)


def _fastest_factor(zeta):
    """|fastest pole| / ω of ``s² + 2ζω s + ω²``: ζ + √(ζ² − 1) for ζ ≥ 1, 1 otherwise."""
    return jnp.where(zeta >= 1.0, zeta + jnp.sqrt(jnp.maximum(zeta * zeta - 1.0, 0.0)), 1.0)


def _hclsmc_map(base, cap: float, observer: bool, substeps: int, dt: float) -> DesignMap:
    # Surface s = ė + Λ1 e + Λ2 ∫e, error poles of ë + Λ1 ė + Λ2 e: ω = √Λ2 with ζ = Λ1/(2ω)
    # kept from the starting gains (a double pole for the hand-tuned ones); cap on the fastest pole.
    zeta = np.asarray(base.lam1) / (2.0 * np.sqrt(np.asarray(base.lam2)))
    variables = {
        "omega": Var("log", 1e-3, cap / np.asarray(_fastest_factor(zeta)), "error poles: Λ2 = ω², Λ1 = 2ζω [rad/s], "
                     "fastest pole ≤ 0.2/dt"),
        "rho": Var("log", 1e-3, cap, "reaching slope R'(0) = k1·α [1/s] ≤ 0.2/dt"),
        "k1": Var("log", 0.0, math.inf, "near-surface reaching magnitude [m/s², rad/s²]"),
        "k2": Var("log", 0.0, math.inf, "far-field magnitude"),
        "beta": Var("log", 0.0, math.inf, "far-field growth rate"),
        "p": Var("lin", 1.0, 3.0, "power of |s| (≥ 1: no linear slope from the far-field term)"),
    }
    names = ["omega", "rho", "k1", "k2", "beta"]
    if observer:
        c_max = EULER_MARGIN * 2.0 * substeps / dt
        variables.update(
            L=Var("log", 1e-3, cap, "observer bandwidth L [1/s] ≤ 0.2/dt"),
            kappa=Var("lin", 4.0, c_max / cap, "injection slope c = k1o·αo = κ·L, κ ≥ 4 (real poles), "
                      "c ≤ 0.5 × the Euler limit 2·substeps/dt"),
            k1o=Var("log", 0.0, math.inf, "observer near-surface magnitude"),
            k2o=Var("log", 0.0, math.inf, "observer far-field magnitude"),
            beta_o=Var("log", 0.0, math.inf, "observer far-field growth rate"),
            p_o=Var("lin", 1.0, 3.0, "observer power of |ε|"),
        )
        names += ["L", "kappa", "k1o", "k2o", "beta_o"]

    def from_gains(g):
        out = dict(omega=jnp.sqrt(_vec(g.lam2)), rho=_vec(g.k1) * _vec(g.alpha), k1=_vec(g.k1), k2=_vec(g.k2),
                   beta=_vec(g.beta), p=_vec(g.p))
        if observer:
            out.update(L=_vec(g.L), kappa=_vec(g.k1o) * _vec(g.alpha_o) / _vec(g.L), k1o=_vec(g.k1o),
                       k2o=_vec(g.k2o), beta_o=_vec(g.beta_o), p_o=_vec(g.p_o))
        return out

    def to_gains(values, b):
        v = {**from_gains(b), **values}
        z = _vec(b.lam1) / (2.0 * jnp.sqrt(_vec(b.lam2)))
        upd = dict(lam1=2.0 * z * v["omega"], lam2=v["omega"] ** 2, k1=v["k1"], alpha=v["rho"] / v["k1"],
                   k2=v["k2"], beta=v["beta"], p=v["p"])
        if observer:
            upd.update(L=v["L"], k1o=v["k1o"], alpha_o=v["kappa"] * v["L"] / v["k1o"], k2o=v["k2o"],
                       beta_o=v["beta_o"], p_o=v["p_o"])
        return b._replace(**upd)

    return DesignMap(variables, from_gains, to_gains, tuple(names))


def _ctc_map(base, cap: float) -> DesignMap:
    zeta = np.asarray(base.kd) / (2.0 * np.sqrt(np.asarray(base.kp)))
    variables = {"omega": Var("log", 1e-3, cap / np.asarray(_fastest_factor(zeta)),
                              "error poles: K_p = ω², K_d = 2ζω [rad/s], fastest pole ≤ 0.2/dt")}

    def to_gains(values, b):
        z = _vec(b.kd) / (2.0 * jnp.sqrt(_vec(b.kp)))
        w = values.get("omega", jnp.sqrt(_vec(b.kp)))
        return b._replace(kp=w * w, kd=2.0 * z * w)

    return DesignMap(variables, lambda g: {"omega": jnp.sqrt(_vec(g.kp))}, to_gains, ("omega",))


def _pd_ff_map(base, cap: float) -> DesignMap:
    # K_p = m ω², K_d = 2 m ω: ω = 2 K_p/K_d, m = K_d²/(4 K_p)
    variables = {"omega": Var("log", 1e-3, cap, "error bandwidth ω = 2K_p/K_d [rad/s] ≤ 0.2/dt"),
                 "m": Var("log", 0.0, math.inf, "inertia the gains assume, K_d²/(4K_p) [kg, kg·m²]")}

    def from_gains(g):
        return {"omega": 2.0 * _vec(g.kp) / _vec(g.kd), "m": _vec(g.kd) ** 2 / (4.0 * _vec(g.kp))}

    def to_gains(values, b):
        v = {**from_gains(b), **values}
        return b._replace(kp=v["m"] * v["omega"] ** 2, kd=2.0 * v["m"] * v["omega"])

    return DesignMap(variables, from_gains, to_gains, ("omega", "m"))


def _stsmc_map(base, cap: float) -> DesignMap:
    variables = {"lam": Var("log", 1e-3, cap, "surface slope λ [1/s] ≤ 0.2/dt"),
                 "k_a": Var("log", 0.0, math.inf, "proportional super-twisting gain"),
                 "k_b": Var("log", 0.0, math.inf, "integral super-twisting gain")}
    return DesignMap(variables, lambda g: {k: _vec(getattr(g, k)) for k in variables},
                     lambda values, b: b._replace(**values), ("lam", "k_a", "k_b"))


def _fsmc_map(base, cap: float) -> DesignMap:
    variables = {"lam": Var("log", 1e-3, cap, "surface slope λ [1/s] ≤ 0.2/dt"),
                 "K_f": Var("log", 0.0, math.inf, "fuzzy output magnitude"),
                 "a": Var("log", 1e-3, cap, "boundary-layer slope K_f/φ_s [1/s] ≤ 0.2/dt"),
                 "b": Var("log", 1e-6, 1.0, "derivative slope K_f/φ_d (< 1, fsmc.py)")}

    def from_gains(g):
        return {"lam": _vec(g.lam), "K_f": _vec(g.K_f), "a": _vec(g.K_f) / _vec(g.phi_s),
                "b": _vec(g.K_f) / _vec(g.phi_d)}

    def to_gains(values, bg):
        v = {**from_gains(bg), **values}
        return bg._replace(lam=v["lam"], K_f=v["K_f"], phi_s=v["K_f"] / v["a"], phi_d=v["K_f"] / v["b"])

    return DesignMap(variables, from_gains, to_gains, ("lam", "K_f", "a", "b"))


GAMMA_W_MAX = 2e5  # nn_tsmc.py "Tuning": marginal at 3e5, divergent at 1e6 on scenario R


def _nn_tsmc_map(base, cap: float, network: bool = True) -> DesignMap:
    variables = {
        "gamma": Var("log", 1e-3, cap, "surface slope Γ [1/s] ≤ 0.2/dt"),
        "ratio": Var("lin", 1.0 + 1e-6, 2.0 - 1e-6, "terminal power r = p_t/q_t in (1, 2)"),
        "k0": Var("log", 0.0, math.inf, "initial switching gain K̂(0) [rad/s²]"),
        "gamma_k": Var("log", 0.0, math.inf, "switching-gain adaptation rate γ_K"),
    }
    names = ["gamma", "ratio", "k0", "gamma_k"]
    if network:
        variables.update(
            gamma_w=Var("log", 0.0, GAMMA_W_MAX, "weight adaptation rate Γ_w ≤ 2e5 (stability margin, nn_tsmc.py)"),
            leak=Var("log", 1e-6, cap, "σ-modification leak rate σ·Γ_w [1/s] ≤ 0.2/dt"),
            widths=Var("log", 1e-2, 10.0, "RBF widths (normalised input units)"),
            in_scale=Var("log", 1e-3, math.inf, "RBF input scales [rad, rad/s]"),
            centres=Var("lin", -3.0, 3.0, "RBF centres (normalised input units)"),
        )
        names += ["gamma_w", "leak", "widths"]

    def from_gains(g):
        out = {"gamma": _vec(g.gamma), "ratio": _vec(g.ratio), "k0": _vec(g.k0), "gamma_k": _vec(g.gamma_k)}
        if network:
            out.update(gamma_w=_vec(g.gamma_w), leak=_vec(g.sigma) * _vec(g.gamma_w), widths=_vec(g.widths),
                       in_scale=_vec(g.in_scale), centres=_vec(g.centres))
        return out

    def to_gains(values, b):
        v = {**from_gains(b), **values}
        upd = {k: v[k] for k in ("gamma", "ratio", "k0", "gamma_k")}
        if network:
            upd.update(gamma_w=v["gamma_w"], sigma=v["leak"] / v["gamma_w"], widths=v["widths"],
                       in_scale=v["in_scale"], centres=v["centres"])
        return b._replace(**upd)

    return DesignMap(variables, from_gains, to_gains, tuple(names))


def design_map(controller: str, base_gains: Any, dt: float, substeps: int = 4) -> DesignMap | None:
    """The :class:`DesignMap` of a registered controller at control period ``dt`` (None if it has none).

    ``substeps``: the observer's Euler sub-steps per period (hclsmc_observer).
    """
    cap = RATE_CAP_PER_DT / dt
    if controller in ("hclsmc", "hclsmc_observer"):
        return _hclsmc_map(base_gains, cap, controller == "hclsmc_observer", substeps, dt)
    if controller == "ctc":
        return _ctc_map(base_gains, cap)
    if controller == "pd_ff":
        return _pd_ff_map(base_gains, cap)
    if controller == "stsmc":
        return _stsmc_map(base_gains, cap)
    if controller == "fsmc":
        return _fsmc_map(base_gains, cap)
    if controller in ("nn_tsmc", "ntsmc"):
        return _nn_tsmc_map(base_gains, cap, network=controller == "nn_tsmc")
    return None


# --------------------------------------------------------------------------
# JSON.


def gains_to_json(gains: Any) -> dict:
    """A JSON-friendly dict of a gains NamedTuple."""
    return {k: np.asarray(v).tolist() for k, v in gains._asdict().items() if v is not None}


def gains_from_json(template: Any, data: Mapping[str, Any]) -> Any:
    """Rebuild a gains NamedTuple from :func:`gains_to_json` output; shapes checked."""
    updates = {}
    for name in template._fields:
        if getattr(template, name) is None and name not in data:
            continue
        if name not in data:
            raise ValueError(f"gains file lacks gain {name!r}")
        try:  # issue #16: a non-numeric or ragged entry names its gain
            value = np.asarray(data[name], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"gain {name!r} in the gains file is not an array of numbers: {data[name]!r:.80}") from None
        want = np.shape(getattr(template, name))
        if value.shape != want:
            raise ValueError(f"gain {name!r} in the gains file has shape {value.shape}, expected {want}")
        updates[name] = jnp.asarray(value)
    unknown = set(data) - set(template._fields)
    if unknown:
        raise ValueError(f"gains file has unknown gains {sorted(unknown)}")
    return template._replace(**updates)
