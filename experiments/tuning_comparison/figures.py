"""Held-out loss vs rollouts per problem (median and spread over seeds), PNG."""
from __future__ import annotations

import os

import numpy as np

from experiments.common import pyplot
from experiments.tuning_comparison.methods import value_at

COLORS = dict(gradient="tab:blue", cma_es="tab:green", random_search="tab:orange", tpe="tab:purple")


def plot_problem(name: str, p: dict, budget: float, path: str) -> str:
    plt = pyplot()
    grid = np.geomspace(p["batch"], budget, 200)  # the start (0 rollouts) shows at the left edge
    best = np.array([np.nan if v is None else v for v in p["best_heldout_any_method"]], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for m, curves in p["curves"].items():
        ran = p.get("method_budget", {}).get(m, budget)
        H = np.array([[value_at(c, b) if b <= ran else np.nan for b in grid] for c in curves],
                     dtype=float)  # (seeds, grid)
        for ax, Y in ((axes[0], H), (axes[1], H / best[:, None])):
            med = np.nanmedian(Y, axis=0)
            ax.plot(grid, med, color=COLORS.get(m), label=m, drawstyle="steps-post")
            ax.fill_between(grid, np.nanmin(Y, axis=0), np.nanmax(Y, axis=0), color=COLORS.get(m), alpha=0.15,
                            step="post")
    axes[1].axhline(1.1, color="k", ls=":", label="within 10 % of the best")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlim(p["batch"], budget)
        ax.set_yscale("log")
        ax.set_xlabel("rollouts spent (forward-rollout equivalents)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("held-out loss of the training-selected incumbent")
    axes[1].set_ylabel("held-out loss / best of any method (per seed)")
    axes[1].legend(fontsize=8)
    seeds = len(best)
    fig.suptitle(f"{name}: {p['n_parameters']} parameters, median and min–max over {seeds} seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_all(metrics: dict, out: str) -> list:
    budget = metrics["config"]["budget"]
    return [plot_problem(n, p, budget, os.path.join(out, f"loss_vs_rollouts_{n}.png"))
            for n, p in metrics["problems"].items()]
