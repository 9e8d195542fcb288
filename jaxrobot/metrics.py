"""Performance metrics of MODELS.md §3 as pure functions of trajectory arrays.

Conventions: ``t`` is (N,) sample times, signals are (N, n). The *stable stage*
is the second half of the run, ``t ≥ t_0 + (t_end − t_0)/2`` by default
(``start`` overrides it). Every function is jittable, vmappable and (where it is
not a max or a threshold crossing) differentiable.
"""
from __future__ import annotations

from typing import Any, Optional

import jax.numpy as jnp

Array = Any


def stable_mask(t: Array, start: Optional[float] = None) -> Array:
    """Boolean (N,) mask of the stable stage (default: second half of the run)."""
    if start is None:
        start = t[0] + 0.5 * (t[-1] - t[0])
    return t >= start


def stable_max_error(t: Array, e: Array, start: Optional[float] = None) -> Array:
    """``max |e|`` over the stable stage, per coordinate: (n,)."""
    m = stable_mask(t, start)[:, None]
    return jnp.max(jnp.where(m, jnp.abs(e), 0.0), axis=0)


def rms_error(e: Array) -> Array:
    """Root-mean-square error over the whole run, per coordinate: (n,)."""
    return jnp.sqrt(jnp.mean(e * e, axis=0))


def convergence_time(t: Array, e: Array, band: float) -> Array:
    """First time after which ``max_i |e_i|`` stays below ``band``; ``inf`` if it never settles.

    Returns ``t[0]`` when the error is inside the band from the start.
    """
    outside = jnp.max(jnp.abs(e), axis=1) >= band  # (N,)
    idx = jnp.arange(t.shape[0])
    last_out = jnp.max(jnp.where(outside, idx, -1))
    settled_at = jnp.where(last_out < 0, t[0], t[jnp.minimum(last_out + 1, t.shape[0] - 1)])
    return jnp.where(last_out == t.shape[0] - 1, jnp.inf, settled_at)


def phase_neighbourhood(t: Array, s: Array, start: Optional[float] = None) -> Array:
    """``max |s|`` over the stable stage and all coordinates: the radius of the
    neighbourhood of the sliding surface that the phase trajectory stays in. ()"""
    m = stable_mask(t, start)[:, None]
    return jnp.max(jnp.where(m, jnp.abs(s), 0.0))


def total_variation_rate(t: Array, u: Array, start: Optional[float] = None) -> Array:
    """Chattering as total variation of u per second over the stable stage, (n,).

    ``Σ_k |u_{k+1} − u_k| / duration``; a smooth input of amplitude A and
    frequency f gives ``4 A f``.
    """
    m = stable_mask(t, start)
    pair = m[1:] & m[:-1]
    tv = jnp.sum(jnp.where(pair[:, None], jnp.abs(jnp.diff(u, axis=0)), 0.0), axis=0)
    duration = jnp.sum(jnp.where(pair, jnp.diff(t), 0.0))
    return tv / duration


def high_frequency_fraction(t: Array, u: Array, cutoff: float, start: Optional[float] = None) -> Array:
    """Fraction of the energy of ``u̇`` above ``cutoff`` Hz over the stable stage, ().

    ``u̇`` is the first difference over the (uniform) sample period; energies are
    one-sided periodogram sums over all coordinates. 0 for a pure low-frequency
    input, close to 1 for sample-to-sample switching.
    """
    m = stable_mask(t, start)
    # A static-length window is needed for the FFT: take the last half, which is the
    # stable stage for the default ``start`` and a superset otherwise (masked below).
    n_half = t.shape[0] // 2
    tt, uu, mm = t[-n_half:], u[-n_half:], m[-n_half:]
    dt = tt[1] - tt[0]
    du = jnp.diff(uu, axis=0) / dt
    du = jnp.where((mm[1:] & mm[:-1])[:, None], du, 0.0)
    spec = jnp.abs(jnp.fft.rfft(du, axis=0)) ** 2
    freqs = jnp.fft.rfftfreq(du.shape[0], d=1.0) / dt
    total = jnp.sum(spec)
    high = jnp.sum(jnp.where((freqs > cutoff)[:, None], spec, 0.0))
    return jnp.where(total > 0, high / jnp.where(total > 0, total, 1.0), 0.0)


def peak(u: Array) -> Array:
    """Peak absolute value per coordinate, (n,)."""
    return jnp.max(jnp.abs(u), axis=0)


def rms(u: Array) -> Array:
    """RMS per coordinate, (n,)."""
    return jnp.sqrt(jnp.mean(u * u, axis=0))


def estimate_error(estimate: Array, truth: Array) -> Array:
    """Euclidean estimation error over time, ``|d̂ − d|``: (N,)."""
    diff = estimate - truth
    return jnp.sqrt(jnp.sum(diff * diff, axis=-1))


def integral_squared_error(t: Array, e: Array) -> Array:
    """``∫ |e|² dt`` by the rectangle rule on the sample grid, ()."""
    dt = t[1] - t[0]
    return jnp.sum(e * e) * dt
