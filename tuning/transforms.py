"""Gains from unconstrained parameters, so that optax can step freely.

Each tunable gain has a constraint: ``"positive"`` (``g = g0 · exp(θ)``: a
multiplicative, scale-free step around the starting gain, ``θ = 0`` at the
start), ``("interval", lo, hi)`` (``g = lo + (hi − lo) σ(θ)``), or ``"real"``
(``g = g0 + θ``). Gains not listed as tunable are frozen: they are not in the
parameter pytree, so no optimiser can move them.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

Array = Any


def _kind(spec) -> str:
    return spec if isinstance(spec, str) else spec[0]


def check_tunable(base_gains: Any, tunable: Sequence[str], constraints: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` naming an unknown gain or an infeasible starting value."""
    fields = base_gains._fields
    for name in tunable:
        if name not in fields:
            raise ValueError(f"unknown gain {name!r}; this controller's gains are {list(fields)}")
        spec = constraints.get(name, "real")
        kind = _kind(spec)
        value = np.asarray(getattr(base_gains, name))
        if kind == "positive" and np.any(value <= 0):
            raise ValueError(f"gain {name!r} must start positive, got {value}")
        if kind == "interval":
            lo, hi = spec[1], spec[2]
            if np.any(value <= lo) or np.any(value >= hi):
                raise ValueError(f"gain {name!r} must start inside ({lo}, {hi}), got {value}")
        if kind not in ("positive", "interval", "real"):
            raise ValueError(f"unknown constraint {spec!r} for gain {name!r}")


def init_params(base_gains: Any, tunable: Sequence[str], constraints: Mapping[str, Any]) -> dict:
    """Unconstrained parameters θ (a dict of arrays) that reproduce ``base_gains``."""
    check_tunable(base_gains, tunable, constraints)
    theta = {}
    for name in tunable:
        value = jnp.asarray(getattr(base_gains, name), dtype=float)
        spec = constraints.get(name, "real")
        if _kind(spec) == "interval":
            lo, hi = spec[1], spec[2]
            frac = (value - lo) / (hi - lo)
            theta[name] = jnp.log(frac) - jnp.log1p(-frac)
        else:
            theta[name] = jnp.zeros_like(value)
    return theta


def to_gains(theta: Mapping[str, Array], base_gains: Any, constraints: Mapping[str, Any]) -> Any:
    """The gains pytree for parameters θ (frozen gains taken from ``base_gains``)."""
    updates = {}
    for name, th in theta.items():
        spec = constraints.get(name, "real")
        g0 = jnp.asarray(getattr(base_gains, name), dtype=th.dtype)
        kind = _kind(spec)
        if kind == "positive":
            updates[name] = g0 * jnp.exp(th)
        elif kind == "interval":
            lo, hi = spec[1], spec[2]
            updates[name] = lo + (hi - lo) * jax.nn.sigmoid(th)
        else:
            updates[name] = g0 + th
    return base_gains._replace(**updates)


def gains_to_json(gains: Any) -> dict:
    """A JSON-friendly dict of a gains NamedTuple."""
    return {k: np.asarray(v).tolist() for k, v in gains._asdict().items()}


def gains_from_json(template: Any, data: Mapping[str, Any]) -> Any:
    """Rebuild a gains NamedTuple from :func:`gains_to_json` output; shapes checked."""
    updates = {}
    for name in template._fields:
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
