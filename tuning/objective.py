"""The tuning objective: per-rollout loss terms from ``jaxrobot.metrics`` and a
risk measure over the batch.

Per rollout (all smooth in the gains):

    ise        = mean_t |e / e_scale|²                  integral squared error / T
    stable     = mean over the stable stage of |e / e_scale|²
    chatter    = mean_t |Δu / (u_scale · dt)|²         energy of u̇
    effort     = mean_t |u / u_scale|²
    saturation = mean_t Σ_i relu(|u_i| / u_limit − 1)²   actuator-limit excess
    diverged   = 1 if the rollout diverged

    loss = Σ_k w_k · term_k / norm_k + w_sat · saturation + w_div · diverged

``norm_k`` makes the weights dimensionless: by default every term is divided
by its batch mean at the starting gains (so ``w_k`` is the relative importance
of a term), or by 1 when ``normalise=False`` (then the weights carry units,
as in an LQR cost). The saturation and divergence terms are never normalised
(they are zero at good starting gains). The batch risk is
the mean, or CVaR_α: the mean of the worst ``⌈(1 − α) B⌉`` rollouts.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxrobot import metrics

Array = Any
TERMS = ("ise", "stable", "chatter", "effort")


class LossWeights(NamedTuple):
    ise: float = 1.0
    stable: float = 1.0
    chatter: float = 0.0
    effort: float = 0.0
    saturation: float = 0.0
    diverged: float = 100.0


def check_weights(w: LossWeights) -> None:
    for name, value in w._asdict().items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"loss weight {name!r} must be a finite number >= 0, got {value!r}")
    if all(getattr(w, k) == 0 for k in TERMS):
        raise ValueError("all loss weights are zero: nothing to optimise")


def loss_terms(traj, e_scale: Array = 1.0, u_scale: Array = 1.0, u_limit: Array = float("inf")) -> dict:
    """The raw per-rollout terms (a dict of scalars) of one trajectory.

    ``u_limit`` (scalar or (n_u,)) is the actuator limit of the saturation term.
    """
    e = traj.error / e_scale
    u = traj.u / u_scale
    t = traj.t
    dt = t[1] - t[0]
    mask = metrics.stable_mask(t)
    stable = jnp.sum(jnp.where(mask[:, None], e * e, 0.0)) / (jnp.sum(mask) * e.shape[1])
    du = jnp.diff(u, axis=0) / dt
    return dict(
        ise=jnp.mean(e * e),
        stable=stable,
        chatter=jnp.mean(du * du),
        effort=jnp.mean(u * u),
        saturation=jnp.mean(jnp.sum(jax.nn.relu(jnp.abs(traj.u) / u_limit - 1.0) ** 2, axis=-1)),
        diverged=traj.diverged.astype(e.dtype),
    )


def combine(terms: dict, weights: LossWeights, norms: dict | None = None) -> Array:
    """Weighted sum of the terms of one rollout (``norms`` per term, default 1)."""
    total = weights.diverged * terms["diverged"] + weights.saturation * terms["saturation"]
    for k in TERMS:
        w = getattr(weights, k)
        if w:
            total = total + w * terms[k] / (1.0 if norms is None else norms[k])
    return total


def risk(losses: Array, measure: str = "mean", alpha: float = 0.9) -> Array:
    """Batch risk of per-rollout losses (B,): ``"mean"`` or ``"cvar"`` at level α."""
    if measure == "mean":
        return jnp.mean(losses)
    if measure == "cvar":
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"CVaR level alpha must be in [0, 1), got {alpha}")
        k = max(1, math.ceil((1.0 - alpha) * losses.shape[0]))
        return jnp.mean(jnp.sort(losses)[-k:])
    raise ValueError(f"unknown risk measure {measure!r}; use 'mean' or 'cvar'")
