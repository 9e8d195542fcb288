"""Held-out evaluation of gains and the figures of a tuning run."""
from __future__ import annotations

import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrobot import metrics
from tuning.problem import Batch, Problem, rollout_batch


def rollouts(problem: Problem, gains: Any, batch: Batch):
    return jax.jit(lambda g, b: rollout_batch(problem, g, b))(gains, batch)


def summarize(trajs) -> dict:
    """Held-out figures over a batch of trajectories (statistics over non-diverged rollouts).

    mean/p95_stable_error: of each rollout's ``max_i max_{stable} |e_i|``;
    chattering_tv: mean over rollouts of the coordinate-mean total variation of u per second;
    effort_rms: mean over rollouts of the RMS of u over all inputs.
    """
    t = trajs.t[0]
    stable = np.asarray(jax.vmap(lambda e: metrics.stable_max_error(t, e))(trajs.error)).max(axis=1)
    tv = np.asarray(jax.vmap(lambda u: metrics.total_variation_rate(t, u))(trajs.u)).mean(axis=1)
    eff = np.asarray(jnp.sqrt(jnp.mean(trajs.u**2, axis=(1, 2))))
    ok = ~np.asarray(trajs.diverged)
    out = dict(n=int(ok.size), diverged=int((~ok).sum()))
    if ok.any():
        out.update(
            mean_stable_error=float(stable[ok].mean()),
            p95_stable_error=float(np.percentile(stable[ok], 95)),
            chattering_tv=float(tv[ok].mean()),
            effort_rms=float(eff[ok].mean()),
        )
    else:
        out.update(mean_stable_error=None, p95_stable_error=None, chattering_tv=None, effort_rms=None)
    return out


def write_json(path: str, data: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, default=lambda o: np.asarray(o).tolist())
    os.replace(tmp, path)


def plot_loss(history, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(np.arange(1, len(history) + 1), history)
    ax.set_xlabel("iteration")
    ax.set_ylabel("training risk (normalised loss)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_before_after(before, after, path: str, title: str, units=("", "", "")) -> None:
    """Median and p5–p95 band of |e_i|(t) over the held-out batch, before vs after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(before.t[0])
    n = before.y.shape[-1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.4 * n), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes)):
        for trajs, label, color in ((before, "hand-tuned", "tab:red"), (after, "tuned", "tab:blue")):
            ok = ~np.asarray(trajs.diverged)
            e = np.abs(np.asarray(trajs.error)[ok, :, i]) + 1e-12
            ax.semilogy(t, np.median(e, axis=0), color=color, label=f"{label} (median)")
            ax.fill_between(t, np.percentile(e, 5, axis=0), np.percentile(e, 95, axis=0), color=color, alpha=0.2)
        ax.set_ylabel(f"|e{i + 1}| {units[i] if i < len(units) else ''}")
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].legend(loc="upper right")
    np.atleast_1d(axes)[0].set_title(title)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
