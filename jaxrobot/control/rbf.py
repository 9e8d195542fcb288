"""Gaussian radial-basis-function (RBF) networks.

A network is the pytree :class:`RBF` ``(c, b, W)``::

    φ_j(x) = exp(−|x − c_j|² / (2 b_j²)),   j = 1..n_c
    f(x)   = Wᵀ φ(x)

with centres ``c`` (n_c, n_in), widths ``b`` (n_c,) and output weights ``W``
(n_c, n_out). The widths are isotropic, so the inputs must be normalised
(each input divided by its own scale) for one width to mean the same in every
direction; the controllers that use a network do that before calling
:func:`features`. Every function takes one input vector ``x`` (n_in,); batch
with ``jax.vmap``. All of it is smooth in ``x``, ``c``, ``b`` and ``W`` (``b > 0``),
so gradients with respect to centres and widths are well defined.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

Array = Any


class RBF(NamedTuple):
    """Gaussian RBF network ``f(x) = Wᵀ φ(x)``."""

    c: Array  # (n_c, n_in) centres
    b: Array  # (n_c,) widths, > 0
    W: Array  # (n_c, n_out) output weights


def features(net: RBF, x: Array) -> Array:
    """Hidden-layer activations ``φ(x)``, (n_c,), for one input ``x`` (n_in,)."""
    # Σ_k (x_k − c_jk)² as n_in elementwise passes over (n_c,) columns: the same numbers as
    # jnp.sum((x − c)², axis=-1), without a (batch, n_c, n_in) temporary reduced over its short
    # minor axis under vmap (6.4× faster for the 3-RRC's 125 × 6 network at batch 1024; the
    # expansion |x|² − 2 c·x + |c|² would be faster still but cancels where x ≈ c_j).
    d2 = sum((x[k] - net.c[:, k]) ** 2 for k in range(net.c.shape[1]))
    return jnp.exp(d2 * (-0.5 / net.b**2))


def output(W: Array, phi: Array) -> Array:
    """``Wᵀ φ``, (n_out,), for weights ``W`` (n_c, n_out) and activations ``φ`` (n_c,).

    A product and a sum over the centres rather than ``W.T @ φ``, which ``vmap`` turns into
    a batched matrix-vector product of tiny dimensions (2× slower on XLA:CPU at batch 1024).
    """
    return jnp.sum(W * phi[:, None], axis=0)


def apply(net: RBF, x: Array) -> Array:
    """Network output ``Wᵀ φ(x)``, (n_out,)."""
    return output(net.W, features(net, x))


def grid_centres(lo: Sequence[float], hi: Sequence[float], counts: Sequence[int]) -> np.ndarray:
    """Centres on a regular grid, (prod(counts), n_in), last input varying fastest.

    Input i gets ``counts[i]`` equally spaced values on ``[lo_i, hi_i]``; a count
    of 1 puts the single value at the midpoint (the network then varies along
    that input only through the Gaussian's decay).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    counts = tuple(int(k) for k in counts)
    if not (lo.shape == hi.shape == (len(counts),)):
        raise ValueError(f"lo, hi and counts must have one entry per input, got {lo.shape}, {hi.shape}, {len(counts)}")
    if any(k < 1 for k in counts):
        raise ValueError(f"grid counts must be >= 1, got {counts}")
    if np.any(hi < lo):
        raise ValueError(f"grid needs hi >= lo, got lo={lo}, hi={hi}")
    axes = [np.linspace(a, b, k) if k > 1 else np.array([0.5 * (a + b)]) for a, b, k in zip(lo, hi, counts)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def grid(lo: Sequence[float], hi: Sequence[float], counts: Sequence[int], n_out: int, width: float = 1.0) -> RBF:
    """A network with grid centres, equal widths and zero weights.

    ``width`` is in units of the grid spacing (the largest spacing over the
    inputs that have more than one centre; 1 if none has). For offline
    least-squares fits prefer 2–3 spacings: with ``width = 1`` a Gaussian grid
    saturates at a few per cent error on smooth functions, with 2.5 it is
    far more accurate (at the price of larger, cancelling weights, which
    ``ridge`` tames; ``tests/test_nn_tsmc.py::test_rbf_least_squares_fits_smooth_function``).
    """
    c = grid_centres(lo, hi, counts)
    spacings = [(b - a) / (k - 1) for a, b, k in zip(lo, hi, counts) if k > 1 and b > a]
    spacing = max(spacings) if spacings else 1.0
    n_c = c.shape[0]
    return RBF(c=jnp.asarray(c), b=jnp.full((n_c,), width * spacing), W=jnp.zeros((n_c, int(n_out))))


def fit_least_squares(net: RBF, X: Array, Y: Array, ridge: float = 0.0) -> RBF:
    """Offline fit of the output weights; centres and widths stay as they are.

    Solves ``min_W |Φ W − Y|² + ridge |W|²`` with ``Φ = φ(X)`` (N, n_c), as the
    least-squares problem ``[Φ; √ridge I] W = [Y; 0]`` (better conditioned than
    the normal equations). ``X`` is (N, n_in), ``Y`` (N, n_out); ``ridge >= 0``
    (0 gives the minimum-norm solution). Returns the network with the new ``W``.
    """
    X, Y = jnp.asarray(X), jnp.asarray(Y)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"X must be (N, n_in) and Y (N, n_out) with the same N, got {X.shape}, {Y.shape}")
    if X.shape[1] != net.c.shape[1]:
        raise ValueError(f"X has {X.shape[1]} inputs, the network expects {net.c.shape[1]}")
    if isinstance(ridge, (int, float)) and (ridge < 0 or not math.isfinite(ridge)):
        raise ValueError(f"ridge must be finite and >= 0, got {ridge}")
    phi = jax.vmap(lambda x: features(net, x))(X)
    n_c = phi.shape[1]
    A = jnp.concatenate([phi, jnp.sqrt(jnp.asarray(ridge, phi.dtype)) * jnp.eye(n_c, dtype=phi.dtype)])
    rhs = jnp.concatenate([Y, jnp.zeros((n_c, Y.shape[1]), Y.dtype)])
    W, *_ = jnp.linalg.lstsq(A, rhs)
    return net._replace(W=W)

