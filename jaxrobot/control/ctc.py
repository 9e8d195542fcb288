"""Computed-torque control (CTC), MODELS.md §3 baseline.

    e = y − y_d,   F = M(y) (ÿ_d − K_d ė − K_p e) + h(y, ẏ),   u = B⁻¹ F

With the exact model the error obeys ``ë + K_d ė + K_p e = 0`` (per
coordinate), so ``K_p = ω²``, ``K_d = 2ζω`` place the poles; a constant
residual ``δ = M⁻¹ d`` leaves the steady error ``δ / K_p`` (no integral
action, as in the seed's baseline). ``"s"`` in ``info`` is ``ė + K_d/2 · e``
(a PD "surface" with the critically damped slope, for the phase-plane
metrics); ``"d_hat"`` is zero. No ``sign`` appears; ``sign_eps`` is unused.
Default gains for scenario U: ω = (34, 58, 58) rad/s for (z, α, β), the
largest that keeps the peak leg force at ≈ 120 N (it grows like ω² from the
initial error; (40, 60) gives 142 N); stable-stage max |e| ≈ (1.5, 1.2, 1.3)e-3,
limited by ``δ/ω²`` (lumped δ ≈ 1 m/s² in z from the 10 % gravity mismatch).
Tuning protocol shared by all controllers: docs/default_gains.md.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from jaxrobot import linalg
from jaxrobot.control.base import Controller, check_gain_length, check_vector_gains

Array = Any


class CTCGains(NamedTuple):
    kp: Array  # (n,) [1/s²]
    kd: Array  # (n,) [1/s]


def validate(gains: CTCGains) -> None:
    """Raise ``ValueError`` naming a non-finite, non-positive or mis-shaped gain."""
    check_vector_gains(gains)


def ctc(sign_eps: float | None = None) -> Controller:
    del sign_eps

    def init(gains, obs, model_fn):
        del model_fn
        check_gain_length(gains, obs.y)
        return ()

    def step(gains, state, obs, model_fn, dt):
        del dt
        model = model_fn(obs.y, obs.yd)
        ref = obs.ref
        e, ed = obs.y - ref.y, obs.yd - ref.yd
        F = model.M @ (ref.ydd - gains.kd * ed - gains.kp * e) + model.h
        u = linalg.solve(model.B, F)  # unrolled, no LAPACK call
        return u, state, {"s": ed + 0.5 * gains.kd * e, "F": F, "d_hat": jnp.zeros_like(e)}

    return Controller(init=init, step=step, validate=validate)
