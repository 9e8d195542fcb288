"""Figures of the scenario-U comparison (numpy trajectories in, PNG files out)."""
from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from experiments.common import pyplot as _plt
from experiments.ups_pu_comparison.definitions import (ACC_UNITS, COLORS, CONVERGENCE_BAND, COORDS, FORCE_UNITS,
                                                       PHASE_CONTROLLERS, POS_UNITS, RATE_UNITS, STYLES)
from jaxrobot import metrics as M


def _grid(n: int):
    cols = 3 if n > 2 else n
    rows = int(math.ceil(n / cols))
    return rows, cols


def fig_reference(trajs: dict, path: str, title: str) -> None:
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex="col", gridspec_kw=dict(width_ratios=[2, 1]))
    any_traj = next(iter(trajs.values()))
    t = any_traj.t
    early = t <= 0.5
    for i in range(3):
        for j, mask in enumerate((slice(None), early)):
            ax = axes[i, j]
            ax.plot(t[mask], any_traj.ref.y[mask, i], "k--", lw=2.0, label="reference $y_d$")
            for name, tr in trajs.items():
                ax.plot(t[mask], tr.y[mask, i], color=COLORS.get(name), lw=1.0, ls=STYLES.get(name, "-"), label=name)
            ax.set_ylabel(f"{COORDS[i]} [{POS_UNITS[i]}]")
            ax.grid(alpha=0.3)
        axes[i, 1].set_title("first 0.5 s" if i == 0 else "")
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8, ncol=2, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_errors(trajs: dict, path: str, title: str) -> None:
    plt = _plt()
    rows, cols = _grid(len(trajs))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), sharex=True, sharey=True, squeeze=False)
    for ax, (name, tr) in zip(axes.flat, trajs.items()):
        for i in range(3):
            ax.semilogy(tr.t, np.maximum(np.abs(tr.error[:, i]), 1e-12), lw=0.8,
                        label=f"|e_{COORDS[i]}| [{POS_UNITS[i]}]")
        ax.axhline(CONVERGENCE_BAND, color="k", ls=":", lw=1.0, label="band 1e-4")
        ax.set_title(name)
        ax.set_ylim(1e-10, 1e-1)
        ax.grid(True, which="major", alpha=0.3)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|tracking error| [m or rad]")
    for ax in list(axes.flat)[len(trajs):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_errors_all(trajs: dict, path: str, title: str) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, tr in trajs.items():
        ax.semilogy(tr.t, np.maximum(np.max(np.abs(tr.error), axis=1), 1e-12), color=COLORS.get(name), lw=0.9,
                    ls=STYLES.get(name, "-"), label=name)
    ax.axhline(CONVERGENCE_BAND, color="k", ls=":", lw=1.0, label="band 1e-4")
    ax.set_ylim(1e-10, 1e-1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max(|e_z| [m], |e_α|, |e_β| [rad])")
    ax.set_title(title)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, ncol=3, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_observer(tr, D_true, band, path: str) -> None:
    plt = _plt()
    t, d_hat = tr.t, tr.info["d_hat"]
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    later = t >= 0.05
    for i in range(3):
        ax = axes[i, 0]
        ax.plot(t, D_true[:, i], "k-", lw=1.8, label="true lumped $D$")
        ax.plot(t, d_hat[:, i], color="tab:blue", lw=1.0, ls="--", label=r"estimate $\hat d = M z_2$")
        ax.plot(t, tr.d[:, i], color="0.6", lw=0.8, label="external $d(t)$ alone")
        lo = min(D_true[later, i].min(), d_hat[later, i].min(), tr.d[:, i].min())
        hi = max(D_true[later, i].max(), d_hat[later, i].max(), tr.d[:, i].max())
        pad = 0.15 * (hi - lo)
        # the t < 0.05 s transient is clipped (see the right column); room above for the legend
        ax.set_ylim(lo - pad, hi + (4 if i == 0 else 1) * pad)
        ax.set_ylabel(f"{COORDS[i]}: D [{FORCE_UNITS[i]}]")
        ax.grid(alpha=0.3)
        ax = axes[i, 1]
        ax.semilogy(t, np.maximum(np.abs(d_hat[:, i] - D_true[:, i]), 1e-12), color="tab:blue", lw=0.8)
        ax.axhline(band[i], color="k", ls=":", label=f"5 % band = {band[i]:.2g} {FORCE_UNITS[i]}")
        ax.set_ylabel(f"|d̂ − D| [{FORCE_UNITS[i]}]")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[0, 0].legend(fontsize=8, loc="upper center", ncol=3)
    axes[0, 0].set_title("HCL observer: estimate vs true lumped disturbance (y-axis clips t < 0.05 s)")
    axes[0, 1].set_title("estimation error")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.text(0.5, 0.005, "D_true = M_model(y) ÿ_true + h_model(y, ẏ) − B_model(y) u  (ÿ_true from the true plant "
             "with friction and d(t)); d̂ = M_model z2", ha="center", fontsize=9)
    fig.tight_layout(rect=(0, 0.025, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_forces(trajs: dict, path: str, title: str) -> None:
    plt = _plt()
    rows, cols = _grid(len(trajs))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), sharex=True, squeeze=False)
    for ax, (name, tr) in zip(axes.flat, trajs.items()):
        for i in range(3):
            ax.plot(tr.t, tr.u[:, i], lw=0.8, label=f"leg {i + 1}")
        ax.set_title(f"{name} (peak {np.max(np.abs(tr.u)):.0f} N)")
        # the t = 0 demand dwarfs the rest: scale to t ≥ 0.3 s so the steady forces stay readable
        steady = tr.u[tr.t >= 0.3] if tr.t[-1] > 0.3 else tr.u  # (a horizon shorter than 0.3 s: all of it)
        lo, hi = steady.min(), steady.max()
        pad = 0.3 * (hi - lo) + 1.0
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("leg force u [N]")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(trajs):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title + " (y-axis may clip the t = 0 peak, given in each title)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_phase(trajs: dict, path: str) -> None:
    plt = _plt()
    names = [n for n in PHASE_CONTROLLERS if n in trajs]
    if not names:
        return
    fig, axes = plt.subplots(2, len(names), figsize=(5 * len(names), 8), squeeze=False)
    for j, name in enumerate(names):
        tr = trajs[name]
        t, s = tr.t, tr.info["s"]
        dt = t[1] - t[0]
        sd = np.vstack([np.zeros((1, 3)), np.diff(s, axis=0) / dt])
        stable = np.asarray(M.stable_mask(jnp.asarray(t)))
        for row, mask, what in ((0, slice(1, None), "whole run"), (1, stable, "stable stage t ≥ T/2")):
            ax = axes[row, j]
            for i in range(3):
                ax.plot(s[mask, i], sd[mask, i], lw=0.6, label=f"{COORDS[i]} [{RATE_UNITS[i]}, {ACC_UNITS[i]}]")
            ax.axhline(0, color="k", lw=0.5)
            ax.axvline(0, color="k", lw=0.5)
            if row == 1:
                r = float(np.max(np.abs(s[stable])))
                ax.set_title(f"{name}: {what}, max|s| = {r:.2g}")
                ax.ticklabel_format(style="sci", scilimits=(-2, 2))
            else:
                ax.set_title(f"{name}: {what}")
            ax.set_xlabel("s [m/s or rad/s]")
            ax.set_ylabel("ṡ [m/s² or rad/s²]")
            ax.grid(alpha=0.3)
        axes[0, j].legend(fontsize=7, loc="best")
    fig.suptitle("phase planes (s, ṡ); s = each controller's own sliding variable, ṡ by backward difference")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)



def write_figures(out_dir: str, trajs: dict, noisy_trajs: dict, D_all: dict, clean: dict, noise_info) -> None:
    """Every figure of a run (noise-free, and the noisy ones when ``noise_info`` is given)."""
    fig_reference(trajs, os.path.join(out_dir, "reference_vs_actual.png"),
                  "scenario U: reference vs actual (noise-free)")
    fig_errors(trajs, os.path.join(out_dir, "tracking_error.png"), "scenario U: tracking error (noise-free)")
    fig_errors_all(trajs, os.path.join(out_dir, "tracking_error_all.png"),
                   "scenario U: |e|∞ per controller (noise-free)")
    fig_forces(trajs, os.path.join(out_dir, "leg_forces.png"), "scenario U: leg forces (noise-free)")
    fig_phase(trajs, os.path.join(out_dir, "phase_planes.png"))
    if "hclsmc_observer" in trajs:
        fig_observer(trajs["hclsmc_observer"], D_all["hclsmc_observer"], np.asarray(clean["hclsmc_observer"]["observer_band"]),
                     os.path.join(out_dir, "observer.png"))
    if noise_info is not None:
        title = (f"measurement noise σ_y = {noise_info['sigma_y'][0]:g} m, {noise_info['sigma_y'][1]:g} rad; "
                 "rates by differencing")
        fig_errors(noisy_trajs, os.path.join(out_dir, "noisy_tracking_error.png"), "tracking error, " + title)
        fig_forces(noisy_trajs, os.path.join(out_dir, "noisy_leg_forces.png"), "leg forces, " + title)
