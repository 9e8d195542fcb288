"""Per-sample result codes of a simulation, usable under ``jit``/``vmap``.

In the style of diffrax's ``RESULTS``: a failure never raises inside a
compiled function; every rollout carries an integer code and the time at
which each failure first happened, and the caller decides (count, penalise,
or raise with :func:`check` outside ``jit``).

Codes (``NAMES[c]`` / ``MESSAGES[c]``), in tie-break order:

    0 OK          nothing below happened
    1 NON_FINITE  the state became non-finite or left |state| < bound (the simulator's ``diverged``)
    2 WORKSPACE   the controlled coordinates left the robot's workspace
    3 STROKE      an actuator (leg length) left its stroke
    4 SINGULAR    near-singular actuation Jacobian (σ_min/σ_max below the robot's tolerance)
    5 KINEMATICS  kinematics failed: IK point unreachable (clipped cos), FK not converged
    6 SATURATED   the input was at its actuator limit for more than a fraction of the run

Recording: a plant may define ``health(params, state) -> Health`` (a NamedTuple
of bool flags, True = violated; the default :func:`all_fine` flags nothing).
The simulator evaluates it on the true state at every control instant and
keeps, per code, the first time it was flagged:

    t_result[c] = min{t_k : flag_c(state_k)}   (inf if never; t_result[OK] = inf)
    result      = argmin_c t_result[c]          (OK if all are inf; ties → lower code)

:func:`classify` adds the post-hoc saturation code from a trajectory's
``saturated`` (N,) record. Flags are comparisons, so they carry no gradient;
:func:`penalty` turns the first-failure times into a per-rollout loss term.

Shapes: one trajectory gives ``result`` () int32 and ``t_result`` (K,) with
K = ``len(NAMES)``; batching is the caller's ``vmap``.
"""
from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

Array = Any

OK, NON_FINITE, WORKSPACE, STROKE, SINGULAR, KINEMATICS, SATURATED = range(7)
NAMES = ("ok", "non_finite", "workspace", "stroke", "singular", "kinematics", "saturated")
MESSAGES = (
    "",
    "the state became non-finite or unbounded",
    "the robot left its workspace",
    "an actuator left its stroke",
    "the actuation Jacobian became near-singular",
    "the kinematics failed (unreachable point or forward kinematics not converged)",
    "the input was saturated for more than the allowed fraction of the run",
)
N_CODES = len(NAMES)
FAILURES = tuple(range(1, N_CODES))


class Health(NamedTuple):
    """Flags of one state, True = violated (scalars, bool). Unset fields mean "fine"."""

    workspace: Any = False
    stroke: Any = False
    singular: Any = False
    kinematics: Any = False


_HEALTH_CODE = {"workspace": WORKSPACE, "stroke": STROKE, "singular": SINGULAR, "kinematics": KINEMATICS}


def all_fine(params: Any, state: Array) -> Health:
    """Default plant hook: nothing to flag."""
    return Health()


def health_vector(h: Health) -> Array:
    """(K,) bool, ``v[c]`` = flag of code c (OK, NON_FINITE and SATURATED are False)."""
    v = [jnp.asarray(False)] * N_CODES
    for field, code in _HEALTH_CODE.items():
        v[code] = jnp.asarray(getattr(h, field), dtype=bool).reshape(())
    return jnp.stack(v)


def no_failure(dtype=float) -> Array:
    """(K,) all inf: the first-failure times of a rollout before it starts."""
    return jnp.full((N_CODES,), jnp.inf, dtype=dtype)


def record(t_result: Array, flags: Array, t: Array) -> Array:
    """``t_result`` updated with the flags (K,) observed at time t (keeps the earliest time)."""
    return jnp.minimum(t_result, jnp.where(flags, t, jnp.inf).astype(t_result.dtype))


def first_code(t_result: Array) -> Array:
    """() int32: the code that happened first (OK when none did; ties go to the lower code)."""
    t_result = jnp.asarray(t_result)
    code = jnp.argmin(t_result[1:]) + 1
    return jnp.where(jnp.isfinite(jnp.min(t_result[1:])), code, OK).astype(jnp.int32)


def saturation_time(saturated: Array, t: Array, threshold: float = 0.05) -> Array:
    """() first time at which more than ``threshold`` of the run's N periods were saturated (inf if never).

    ``saturated`` (N,) bool, ``t`` (N,): the limit is crossed at the first k
    with ``Σ_{j≤k} saturated_j > threshold · N``.
    """
    saturated = jnp.asarray(saturated, bool)
    n = saturated.shape[0]
    over = jnp.cumsum(saturated.astype(jnp.int32)) > threshold * n
    return jnp.where(jnp.any(over), t[jnp.argmax(over)], jnp.inf).astype(jnp.result_type(t, float))


class Outcome(NamedTuple):
    """Result of one rollout: ``code`` () int32 and first times ``t_result`` (K,)."""

    code: Array
    t_result: Array


def classify(traj: Any, saturation_threshold: float = 0.05) -> Outcome:
    """The full outcome of one trajectory (pure; vmap it over a batch).

    Starts from the simulator's ``traj.t_result`` (or, for a trajectory
    without it, from ``traj.t_diverged``) and adds SATURATED from
    ``traj.saturated`` (N,) when the trajectory records it.
    """
    t_res = getattr(traj, "t_result", None)
    if t_res is None:
        t_res = no_failure(jnp.result_type(traj.t, float)).at[NON_FINITE].set(traj.t_diverged)
    saturated = getattr(traj, "saturated", None)
    if saturated is not None:
        t_res = t_res.at[SATURATED].set(saturation_time(saturated, traj.t, saturation_threshold))
    return Outcome(code=first_code(t_res), t_result=t_res)


def penalty(t_result: Array, horizon: float, weights: Optional[Mapping[str, float]] = None) -> Array:
    """Per-rollout loss term ``Σ_c w_c · (1 − t_c / T)⁺``: the fraction of the horizon spent after
    each code first happened (0 for codes that never did, 1 for one flagged at t = 0).

    ``weights`` maps code names to w_c (default 1 for every failure code).
    Piecewise constant in the gains (no gradient): it ranks iterates and
    rollouts; the smooth loss terms carry the gradient.
    """
    t_result = jnp.asarray(t_result)
    frac = jnp.clip(1.0 - t_result / horizon, 0.0, 1.0)  # inf → 0
    w = np.zeros(N_CODES)
    for c in FAILURES:
        w[c] = 1.0 if weights is None else float(weights.get(NAMES[c], 0.0))
    return jnp.sum(jnp.asarray(w, frac.dtype) * frac, axis=-1)


# ---------------------------------------------------------------------------
# Host-side helpers (numpy in, Python out).


def count(codes: Array) -> dict:
    """``{name: number of samples whose (first) result is that code}`` for codes (B,), every name present."""
    codes = np.asarray(codes).reshape(-1).astype(int)
    if codes.size and (codes.min() < 0 or codes.max() >= N_CODES):
        raise ValueError(f"result codes must be in [0, {N_CODES - 1}], got {sorted(set(codes.tolist()))}")
    counts = np.bincount(codes, minlength=N_CODES)
    return {name: int(counts[c]) for c, name in enumerate(NAMES)}


def count_any(t_result: Array) -> dict:
    """``{name: number of samples that hit the code at any time}`` for t_result (B, K) (OK: none hit)."""
    t_result = np.asarray(t_result).reshape(-1, N_CODES)
    hit = np.isfinite(t_result)
    out = {name: int(hit[:, c].sum()) for c, name in enumerate(NAMES) if c != OK}
    return {"ok": int((~hit[:, 1:].any(axis=1)).sum()), **out}


def name(code: int) -> str:
    """Name of an integer code; ``ValueError`` for an unknown one."""
    code = int(code)
    if not 0 <= code < N_CODES:
        raise ValueError(f"unknown result code {code}; codes are 0..{N_CODES - 1} = {NAMES}")
    return NAMES[code]


def check(code: Array, t_result: Optional[Array] = None) -> None:
    """Raise ``ValueError`` naming the failure (and when it first happened) unless every code is OK.

    Concrete inputs only (call it outside ``jit``): the ``throw=True`` path of diffrax.
    """
    codes = np.asarray(code).reshape(-1).astype(int)
    bad = np.flatnonzero(codes != OK)
    if bad.size == 0:
        return
    i, c = int(bad[0]), int(codes[bad[0]])
    when = ""
    if t_result is not None:
        when = f" at t = {float(np.asarray(t_result).reshape(-1, N_CODES)[i, c]):.6g} s"
    which = f"sample {i}: " if codes.size > 1 else ""
    more = f" ({bad.size} of {codes.size} samples failed)" if codes.size > 1 else ""
    raise ValueError(f"{which}{NAMES[c]}: {MESSAGES[c]}{when}{more}")


# ---------------------------------------------------------------------------
# Conditioning helper for health hooks (closed form: no LAPACK call in the loop).


def _lam_max_sym3(A: Array) -> Array:
    """Largest eigenvalue of a symmetric 3×3 matrix, trigonometric solution of its cubic:
    q = tr A / 3, p = ‖A − qI‖_F / √6, λ_max = q + 2p cos(arccos(det((A − qI)/p)/2) / 3)."""
    q = jnp.trace(A) / 3.0
    B = A - q * jnp.eye(3, dtype=A.dtype)
    p = jnp.sqrt(jnp.sum(B * B) / 6.0)
    p_safe = jnp.where(p > 0, p, 1.0)
    r = jnp.clip(det3(B / p_safe) / 2.0, -1.0, 1.0)
    return jnp.where(p > 0, q + 2.0 * p * jnp.cos(jnp.arccos(r) / 3.0), q)


def _adjugate_sym3(A: Array) -> Array:
    c = lambda i, j, k, l: A[i, k] * A[j, l] - A[i, l] * A[j, k]  # noqa: E731
    a00, a11, a22 = c(1, 2, 1, 2), c(0, 2, 0, 2), c(0, 1, 0, 1)
    a01, a02, a12 = -c(0, 2, 1, 2), c(0, 1, 1, 2), -c(0, 1, 0, 2)
    return jnp.stack([jnp.stack([a00, a01, a02]), jnp.stack([a01, a11, a12]), jnp.stack([a02, a12, a22])])


def sigma_ratio3(J: Array) -> Array:
    """``σ_min(J) / σ_max(J)`` of a 3×3 matrix in closed form (no LAPACK call in the loop).

    With ``A = JᵀJ`` (eigenvalues λ1 ≥ λ2 ≥ λ3 = σ²), the adjugate ``adj A`` has
    the largest eigenvalue λ1 λ2, so ``λ3 / λ1 = det(J)² / (λ_max(A) · λ_max(adj A))``:
    only largest eigenvalues (trigonometric formula) and a determinant appear,
    so small ratios keep their relative accuracy (≈ 1e-8 relative even for
    repeated singular values, for ratios down to ~1e-5 in float64: det(J) has an
    absolute error ~eps·σ_max³).
    Not meant to be differentiated (health hooks compare it with a tolerance).
    """
    J = jax.lax.stop_gradient(jnp.asarray(J))
    scale = jnp.max(jnp.abs(J))
    J = J / jnp.where(scale > 0, scale, 1.0)  # the ratio is scale-free; this keeps det(J)² from underflowing
    A = J.T @ J
    l1 = _lam_max_sym3(A)
    l12 = _lam_max_sym3(_adjugate_sym3(A))
    den = l1 * l12
    ratio2 = det3(J) ** 2 / jnp.where(den > 0, den, 1.0)
    return jnp.where(den > 0, jnp.sqrt(jnp.clip(ratio2, 0.0, 1.0)), 0.0)


def det3(A: Array) -> Array:
    """Determinant of a 3×3 matrix by cofactors (no LAPACK)."""
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
