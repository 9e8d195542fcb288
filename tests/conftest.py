"""Tests run in float64 (DESIGN.md: numerical hygiene).

They also compile without XLA:CPU's fusion emitters (``--xla_cpu_use_fusion_emitters=false``,
set here before JAX starts its backend, and inherited by the subprocesses the tests start with
this environment): compiling is what the suite spends its time on, and without the emitters it
is 1.5–3× faster (the tuner's gradient is compiled that way anyway, ``tuning.trainer``). The
numbers are the same up to rounding; a flag already in XLA_FLAGS wins.
"""
import os

_FLAG = "--xla_cpu_use_fusion_emitters"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_FLAG}=false".strip()

import jax  # noqa: E402  (after XLA_FLAGS)

jax.config.update("jax_enable_x64", True)
