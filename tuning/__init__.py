"""Gain tuning by gradient descent through the closed-loop simulation.

Public surface: :class:`Problem` / :func:`named_problem` (what to tune),
:func:`make_batch` (perturbed rollouts), :class:`LossWeights` and
:class:`TrainConfig` (how), :func:`train` (the loop, with checkpoints),
:func:`summarize` (held-out figures). The CLI is ``python -m tuning``.
"""
from tuning.objective import LossWeights, risk
from tuning.problem import Batch, Problem, make_batch, named_problem, rollout_batch
from tuning.report import summarize
from tuning.trainer import TrainConfig, train
from tuning.transforms import init_params, to_gains

__all__ = ["Batch", "LossWeights", "Problem", "TrainConfig", "init_params", "make_batch", "named_problem",
           "risk", "rollout_batch", "summarize", "to_gains", "train"]
