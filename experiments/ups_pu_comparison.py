"""``python -m experiments.ups_pu_comparison``: seed 000's controller comparison on scenario U.

    python -m experiments.ups_pu_comparison                      # 4 s, noise-free + noisy run
    python -m experiments.ups_pu_comparison --no-noise           # the primary, noise-free run only
    python -m experiments.ups_pu_comparison --noise-y 1e-6 1e-5 1e-5 --noise-seed 0

Six configurations (MODELS.md §3) with the registry's default gains for robot
``"ups_pu"`` (tuning protocol: docs/default_gains.md) on
scenario U (MODELS.md §4), ``sign`` exact as in the papers (``sign_eps = None``;
only STSMC contains a ``sign``): ``hclsmc_observer``, ``hclsmc``, ``ctc``,
``pd_ff``, ``fsmc``, ``stsmc``. One jitted simulation per controller, reused
for the noise-free and the noisy run.

Writes ``results/ups_pu_comparison/``:
  reference_vs_actual.png   y_d(t) and y(t) per coordinate, every controller
  tracking_error.png        |e_i(t)| per controller, log scale (band 1e-4 marked)
  tracking_error_all.png    |e(t)|∞ of every controller on one log axis
  observer.png              hclsmc_observer: d̂ vs the true lumped disturbance, and |d̂ − D_true|
  leg_forces.png            u(t) per controller (3 legs)
  phase_planes.png          (s, ṡ) for hclsmc_observer, fsmc, stsmc (whole run and stable stage)
  noisy_tracking_error.png, noisy_leg_forces.png   the same under measurement noise
  metrics.json              ``controllers.<name>`` (noise-free) and ``noisy.controllers.<name>``
  table.md                  the tables (also printed)

Definitions (also written to metrics.json):

- tracking error ``e = y − y_d`` of the TRUE plant (m for z, rad for α, β);
  stable stage ``t ≥ T/2``; ``stable_max_error`` = max |e_i| there, (3,);
  ``rms_error`` over the whole run, (3,); ``convergence_time`` = first time after
  which ``|e|∞ < 1e-4`` holds for the rest of the run (``null`` = never);
- ``phase_neighbourhood`` = max_i max |s_i| over the stable stage, with ``s`` the
  controller's OWN sliding variable as it computed it (HCLSMC: ė + Λ1 e + Λ2 ∫e;
  FSMC, STSMC: ė + λ e with their own λ; CTC, PD+FF: the PD "surface" they report):
  the surfaces differ, so this number compares like with like only up to the slopes;
  ``ṡ`` in the phase plots is the backward difference of the sampled s;
- ``chattering_tv`` = total variation of u per second over the stable stage, per leg (3,) [N/s];
  ``chattering_hf`` = fraction of the energy of u̇ above 20 Hz over the stable stage;
  ``peak_force`` = max_t |u_i| per leg (3,) [N];
- true lumped disturbance (what the observer estimates): everything that makes the
  nominal model (masses × 0.9, no friction) wrong, plus d(t), in generalized forces::

      D_true = M_model(y) ÿ_true + h_model(y, ẏ) − B_model(y) u,
      ÿ_true = ups_pu.forward_dynamics(true params, y, ẏ, u, d(t))

  at each control instant (true state, the applied u, the recorded d); the
  observer's ``d̂ = M z2`` is in the same units (N for z, N·m for α, β).
  ``observer_convergence_time`` = first time after which
  ``max_i |d̂_i − D_true,i| / band_i < 1`` for the rest of the run, with
  ``band_i = 5 % · max |D_true,i|`` over the stable stage (the disturbance amplitude
  once the initial transient is over); ``observer_stable_error`` = max |d̂_i − D_true,i|
  over the stable stage, (3,).

Measurement noise (second, secondary run): additive Gaussian noise on the
measured positions, ``σ_y`` per coordinate (default 1 µm on z and 1e-5 rad on
α, β: a 1 µm leg encoder seen through the kinematics, r_b = 0.12 m), and rates
obtained the way a real controller gets them, by the backward difference of
the noisy position at the control rate: ``η_ẏ,k = (η_y,k − η_y,k−1) / dt`` (so
σ_ẏ = √2 σ_y / dt ≈ 1.4e-3 m/s, 1.4e-2 rad/s). The same noise realisation
(``PRNGKey(--noise-seed)``) for every controller; errors are those of the true plant.
"""
from __future__ import annotations

import argparse
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import json_float as _f, json_list as _l, pyplot as _plt, sci as _e
from experiments.common import to_numpy as _np, write_json as _write_json
from jaxrobot import metrics as M
from jaxrobot import robots
from jaxrobot.control import registry
from jaxrobot.robots import ups_pu
from jaxrobot.robots.ups_pu import scenario_u
from jaxrobot.sim import check_simulation, simulate
from tuning.transforms import gains_to_json as _gains_dict

ROBOT = "ups_pu"
CONTROLLERS = ("hclsmc_observer", "hclsmc", "ctc", "pd_ff", "fsmc", "stsmc")
PHASE_CONTROLLERS = ("hclsmc_observer", "fsmc", "stsmc")
CONVERGENCE_BAND = 1e-4  # [m or rad], |e|∞
COARSE_BAND = 1e-3  # reported too (the registry notes use it)
HF_CUTOFF = 20.0  # [Hz]
OBSERVER_BAND_REL = 0.05  # of max |D_true,i| over the stable stage
DEFAULT_NOISE_Y = (1e-6, 1e-5, 1e-5)  # [m, rad, rad]
SIGN_EPS = None  # exact sign, as in the papers

COORDS = ("z", "α", "β")
POS_UNITS = ("m", "rad", "rad")
RATE_UNITS = ("m/s", "rad/s", "rad/s")
ACC_UNITS = ("m/s²", "rad/s²", "rad/s²")
FORCE_UNITS = ("N", "N·m", "N·m")
COLORS = dict(hclsmc_observer="tab:blue", hclsmc="tab:cyan", ctc="tab:red", pd_ff="tab:orange",
              fsmc="tab:green", stsmc="tab:purple")
STYLES = dict(pd_ff="--")  # pd_ff and ctc nearly coincide here: keep both visible

# What seed 000 reports (section 5); its tables and figures were lost, these are the numbers in its text.
SEED_REPORTED = dict(
    hclsmc_tracking_error=2e-5,
    fsmc_tracking_error=1e-4,
    hclsmc_convergence_s=0.3,
    observer_tracking_s=0.1,
    observer_error=1e-3,
    phase_neighbourhood=dict(hclsmc=0.02, fsmc=0.2, stsmc=0.1),
)


# --------------------------------------------------------------------------
# True lumped disturbance.


def lumped_disturbance(plant_params, model_params, y, yd, u, d):
    """``D = M_m(y) ÿ + h_m(y, ẏ) − B_m(y) u`` with ``ÿ`` from the TRUE plant, (3,) (one sample).

    ``ÿ = ups_pu.forward_dynamics(plant_params, y, ẏ, u, d)``; ``M_m, h_m, B_m`` from the
    nominal model (``model_params``). This is the generalized force that the nominal
    model misses, i.e. what ``d̂ = M z2`` of the HCL observer estimates.
    """
    ydd = ups_pu.forward_dynamics(plant_params, y, yd, u, d)
    m = ups_pu.control_model(model_params, y, yd)
    return m.M @ ydd + m.h - m.B @ u


def true_lumped_disturbance(plant_params, model_params, y, yd, u, d):
    """:func:`lumped_disturbance` along a trajectory: inputs (N, 3), output (N, 3)."""
    f = lambda *a: lumped_disturbance(plant_params, model_params, *a)
    return jax.vmap(f)(y, yd, u, d)


# --------------------------------------------------------------------------
# Simulation and metrics.


def make_noise(key, n_steps: int, dt: float, sigma_y) -> np.ndarray:
    """(N, 2, 3) measurement noise: Gaussian on y, its backward difference / dt on ẏ."""
    sigma_y = jnp.broadcast_to(jnp.asarray(sigma_y, dtype=float), (3,))
    eta_y = jax.random.normal(key, (n_steps + 1, 3)) * sigma_y
    eta_yd = (eta_y[1:] - eta_y[:-1]) / dt
    return jnp.stack([eta_y[1:], eta_yd], axis=1)


def make_simulator(scenario, name: str):
    """A jitted ``(gains, noise) -> (trajectory, D_true)`` for controller ``name`` (sign exact)."""
    controller = registry.make(name, sign_eps=SIGN_EPS)
    sc = scenario

    def sim(gains, noise):
        traj = simulate(sc.plant, controller, gains, sc.plant_params, sc.model_params, sc.state0,
                        sc.reference, sc.disturbance, sc.config, noise=noise)
        D = true_lumped_disturbance(sc.plant_params, sc.model_params, traj.y, traj.yd, traj.u, traj.d)
        return traj, D

    return controller, jax.jit(sim)


def controller_metrics(traj, D_true=None) -> dict:
    """The metrics of one run (plain Python numbers; ``None`` = never / not finite)."""
    t, e, u = traj.t, traj.error, traj.u
    s = traj.info["s"]
    out = {
        "stable_max_error": _l(M.stable_max_error(t, e)),
        "rms_error": _l(M.rms_error(e)),
        "convergence_time": _f(M.convergence_time(t, e, CONVERGENCE_BAND)),
        "convergence_time_1e-3": _f(M.convergence_time(t, e, COARSE_BAND)),
        "phase_neighbourhood": _f(M.phase_neighbourhood(t, s)),
        "chattering_tv": _l(M.total_variation_rate(t, u)),
        "chattering_hf": _f(M.high_frequency_fraction(t, u, HF_CUTOFF)),
        "peak_force": _l(M.peak(u)),
        "rms_force": _l(M.rms(u)),
        "diverged": bool(traj.diverged),
    }
    if D_true is not None:
        out.update(observer_metrics(t, traj.info["d_hat"], D_true))
    return out


def observer_metrics(t, d_hat, D_true) -> dict:
    """Observer convergence time and stable-stage error against the true lumped disturbance."""
    stable = np.asarray(M.stable_mask(t))
    amplitude = np.max(np.abs(np.asarray(D_true)[stable]), axis=0)
    band = OBSERVER_BAND_REL * amplitude
    err = jnp.asarray(d_hat) - jnp.asarray(D_true)
    return dict(
        observer_convergence_time=_f(M.convergence_time(t, err / band, 1.0)),
        observer_stable_error=_l(M.stable_max_error(t, err)),
        observer_band=_l(band),
        observer_stable_error_relative=_l(np.asarray(M.stable_max_error(t, err)) / amplitude),
        lumped_disturbance_amplitude=_l(amplitude),
    )


# --------------------------------------------------------------------------
# Tables.


def _t(x):
    return "never" if x is None else f"{x:.3f}"


def _within(x):
    return "never stays in the band" if x is None else f"within {x:.3f} s"


def _seed_column(name: str) -> str:
    r = SEED_REPORTED
    if name in ("hclsmc_observer", "hclsmc"):
        return (f"error {r['hclsmc_tracking_error']:.0e}, within {r['hclsmc_convergence_s']} s, "
                f"max\\|s\\| {r['phase_neighbourhood']['hclsmc']}")
    if name == "fsmc":
        return f"error {r['fsmc_tracking_error']:.0e}, max\\|s\\| {r['phase_neighbourhood']['fsmc']}"
    if name == "stsmc":
        return f"max\\|s\\| {r['phase_neighbourhood']['stsmc']} (accuracy \"not better\" than HCLSMC)"
    return "\"substantially\" worse than HCLSMC (no number)"


def controller_table(results: dict, seed_column: bool = True) -> str:
    head = ("| controller | stable max\\|e\\| z [m], α, β [rad] | RMS e z, α, β | t(1e-4) [s] | t(1e-3) [s] "
            "| max\\|s\\| stable | TV u [N/s] (legs 1–3) | u̇ energy > 20 Hz | peak \\|u\\| [N] |")
    sep = "|" + "---|" * 9
    if seed_column:
        head += " seed 000 reports |"
        sep += "---|"
    rows = [head, sep]
    for name, m in results.items():
        cells = [
            f"`{name}`" + (" (diverged)" if m["diverged"] else ""),
            " ".join(_e(v) for v in m["stable_max_error"]),
            " ".join(_e(v) for v in m["rms_error"]),
            _t(m["convergence_time"]),
            _t(m["convergence_time_1e-3"]),
            _e(m["phase_neighbourhood"]),
            " ".join("—" if v is None else f"{v:.1f}" for v in m["chattering_tv"]),
            _e(m["chattering_hf"]),
            "—" if None in m["peak_force"] else f"{max(m['peak_force']):.0f}",
        ]
        if seed_column:
            cells.append(_seed_column(name))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def seed_table(results: dict) -> str:
    """Seed 000's reported figures beside ours (only the rows we have)."""
    r = SEED_REPORTED
    rows = ["| quantity | seed 000 | this reproduction |", "|---|---|---|"]

    def worst(name):
        return max(results[name]["stable_max_error"]) if name in results else None

    if "hclsmc" in results or "hclsmc_observer" in results:
        ours = "; ".join(f"`{n}` {_e(worst(n))}" for n in ("hclsmc_observer", "hclsmc") if n in results)
        rows.append(f"| HCLSMC stable tracking error (max over z, α, β) | {r['hclsmc_tracking_error']:.0e} | {ours} |")
    if "fsmc" in results:
        rows.append(f"| fuzzy SMC stable tracking error | {r['fsmc_tracking_error']:.0e} | {_e(worst('fsmc'))} |")
    if "stsmc" in results:
        rows.append(f"| super-twisting SMC stable tracking error | no number (\"without compromising accuracy\") "
                    f"| {_e(worst('stsmc'))} |")
    conv = "; ".join(f"`{n}` t(1e-4) = {_t(results[n]['convergence_time'])} s, "
                     f"t(1e-3) = {_t(results[n]['convergence_time_1e-3'])} s"
                     for n in ("hclsmc_observer", "hclsmc") if n in results)
    if conv:
        rows.append(f"| HCLSMC convergence | within {r['hclsmc_convergence_s']} s | {conv} |")
    if "hclsmc_observer" in results:
        m = results["hclsmc_observer"]
        rel = " ".join(_e(v) for v in m["observer_stable_error_relative"])
        rows.append(f"| observer tracks the disturbance | within {r['observer_tracking_s']} s, error ~"
                    f"{r['observer_error']:.0e} | {_within(m['observer_convergence_time'])} "
                    f"(5 % band); stable error {' '.join(_e(v) for v in m['observer_stable_error'])} "
                    f"N, N·m, N·m (relative {rel}) |")
    for n, key in (("hclsmc_observer", "hclsmc"), ("hclsmc", "hclsmc"), ("fsmc", "fsmc"), ("stsmc", "stsmc")):
        if n in results:
            rows.append(f"| phase-plane neighbourhood max\\|s\\|, `{n}` | {r['phase_neighbourhood'][key]} "
                        f"| {_e(results[n]['phase_neighbourhood'])} |")
    return "\n".join(rows)


def _ranking(results: dict) -> list:
    finite = [(max(m["stable_max_error"]), n) for n, m in results.items()
              if None not in m["stable_max_error"] and not m["diverged"]]
    return [n for _, n in sorted(finite)]


def write_tables(out_dir: str, clean: dict, noisy: dict | None, noise_info: dict | None, horizon: float) -> str:
    parts = [f"### Scenario U, noise-free ({horizon:g} s, dt = 1 ms, sign exact, registry defaults)", "",
             controller_table(clean), "",
             "Stable stage: t ≥ T/2. max|s| uses each controller's own sliding variable (different slopes).",
             "", "### Seed 000's reported figures vs ours (noise-free)", "", seed_table(clean), "",
             "Accuracy ranking (worst coordinate of the stable max error), noise-free: "
             + " < ".join(f"`{n}`" for n in _ranking(clean))]
    if noisy is not None:
        sy = noise_info["sigma_y"]
        parts += ["", f"### Scenario U with measurement noise (secondary): σ_y = {sy[0]:g} m, {sy[1]:g} rad, "
                  f"{sy[2]:g} rad; rates by backward difference (σ_ẏ ≈ {noise_info['sigma_yd'][0]:.1e} m/s, "
                  f"{noise_info['sigma_yd'][1]:.1e} rad/s)", "", controller_table(noisy, seed_column=False), "",
                  "Accuracy ranking with noise: " + " < ".join(f"`{n}`" for n in _ranking(noisy))]
        if "hclsmc_observer" in noisy:
            m = noisy["hclsmc_observer"]
            parts += ["", f"Observer with noise: {_within(m['observer_convergence_time'])} (5 % band), stable "
                      f"error {' '.join(_e(v) for v in m['observer_stable_error'])} N, N·m, N·m (relative "
                      f"{' '.join(_e(v) for v in m['observer_stable_error_relative'])})."]
    text = "\n".join(parts) + "\n"
    with open(os.path.join(out_dir, "table.md"), "w") as f:
        f.write(text)
    return text


# --------------------------------------------------------------------------
# Figures.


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
        steady = tr.u[tr.t >= 0.3]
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


# --------------------------------------------------------------------------
# The experiment.


def run_experiment(out_dir: str, controllers=CONTROLLERS, horizon: float = 4.0, dt: float = 1e-3,
                   substeps: int = 1, noise_y=DEFAULT_NOISE_Y, noise_seed: int = 0, figures: bool = True,
                   keep_trajectories: bool = False, log=print) -> dict:
    """Run scenario U for ``controllers`` (noise-free, then with noise unless ``noise_y`` is None),
    write figures, ``metrics.json`` and ``table.md`` into ``out_dir``; return the metrics dict
    (plus ``table``, and ``trajectories = {name: (traj, D_true)}`` of the noise-free runs
    if ``keep_trajectories``)."""
    for name in controllers:
        if name not in registry.CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}; known: {list(registry.CONTROLLERS)}")
    os.makedirs(out_dir, exist_ok=True)
    t_start = time.perf_counter()
    sc = scenario_u(horizon=horizon, dt=dt, substeps=substeps)
    check_simulation(sc.plant, sc.plant_params, sc.model_params, sc.state0, sc.reference, sc.config)
    n_steps = sc.config.n_steps
    zero_noise = jnp.zeros((n_steps, 2, 3))
    noise = None if noise_y is None else make_noise(jax.random.PRNGKey(noise_seed), n_steps, dt, noise_y)

    clean, noisy, trajs, noisy_trajs, D_all, timing = {}, {}, {}, {}, {}, {}
    for name in controllers:
        gains = robots.get(ROBOT).default_gains(name)
        controller, sim = make_simulator(sc, name)
        controller.validate(gains)
        t0 = time.perf_counter()
        sim = sim.lower(gains, zero_noise).compile()
        tc = time.perf_counter()
        traj, D = jax.block_until_ready(sim(gains, zero_noise))
        t1 = time.perf_counter()
        traj, D = _np(traj), np.asarray(D)
        m = controller_metrics(traj, D if name == "hclsmc_observer" else None)
        m.update(sign_eps=SIGN_EPS, gains=_gains_dict(gains))
        clean[name], trajs[name] = m, traj
        D_all[name] = D
        timing[name] = dict(compile_s=tc - t0, run_s=t1 - tc)
        msg = (f"[{name:15s}] noise-free: stable max|e| {' '.join(_e(v) for v in m['stable_max_error'])}, "
               f"t(1e-4) {_t(m['convergence_time'])}, max|s| {_e(m['phase_neighbourhood'])}, "
               f"peak {max(v or np.inf for v in m['peak_force']):.0f} N (compile {tc - t0:.1f} s, run {t1 - tc:.1f} s)")
        if noise is not None:
            t2 = time.perf_counter()
            ntraj, nD = jax.block_until_ready(sim(gains, noise))
            timing[name]["noisy_run_s"] = time.perf_counter() - t2
            ntraj, nD = _np(ntraj), np.asarray(nD)
            nm = controller_metrics(ntraj, nD if name == "hclsmc_observer" else None)
            nm.update(sign_eps=SIGN_EPS)
            noisy[name], noisy_trajs[name] = nm, ntraj
            msg += f"; noisy: {' '.join(_e(v) for v in nm['stable_max_error'])}"
        log(msg)

    noise_info = None
    if noise is not None:
        sy = np.broadcast_to(np.asarray(noise_y, dtype=float), (3,))
        noise_info = dict(sigma_y=sy.tolist(), sigma_yd=(math.sqrt(2) * sy / dt).tolist(), seed=noise_seed,
                          model="y: additive Gaussian, std sigma_y per coordinate [m, rad, rad]; ẏ: backward "
                                "difference of the position noise over dt (σ_ẏ = √2 σ_y / dt); same "
                                "realisation for every controller, PRNGKey(seed)")

    out = dict(
        scenario="U (MODELS.md §4)", robot=ROBOT,
        config=dict(horizon=horizon, dt=dt, substeps=substeps, stable_stage_start=horizon / 2),
        sign="exact (sign_eps = null): jnp.sign in STSMC, as in the papers; the other laws contain no sign",
        gains="jaxrobot.robots.get('ups_pu').default_gains(name); tuning protocol in docs/default_gains.md",
        definitions=dict(
            stable_max_error="max_{t >= T/2} |e_i|, e = y - y_d of the true plant, per coordinate (z [m], α, β [rad])",
            rms_error="RMS of e_i over the whole run, per coordinate",
            convergence_time=f"first t after which max_i |e_i| < {CONVERGENCE_BAND:g} for the rest of the run [s]; "
                             "null = never",
            **{"convergence_time_1e-3": f"the same with band {COARSE_BAND:g}"},
            phase_neighbourhood="max_i max_{t >= T/2} |s_i|, s = the controller's own sliding variable "
                                "(computed from the measurements)",
            chattering_tv="total variation of u per second over the stable stage, per leg [N/s]",
            chattering_hf=f"fraction of the energy of du/dt above {HF_CUTOFF:g} Hz over the stable stage",
            peak_force="max_t |u_i| per leg [N]", rms_force="RMS of u_i per leg [N]",
            true_lumped_disturbance="D_true = M_model(y) ÿ_true + h_model(y, ẏ) − B_model(y) u, "
                                    "ÿ_true = ups_pu.forward_dynamics(true params, y, ẏ, u, d(t)); "
                                    "generalized forces (N, N·m, N·m), same units as d̂ = M z2",
            observer_convergence_time=f"first t after which max_i |d̂_i − D_true,i| / band_i < 1 for the rest "
                                      f"of the run, band_i = {OBSERVER_BAND_REL:g} · max_(t >= T/2) |D_true,i| "
                                      "(observer_band) [s]",
            observer_stable_error="max_{t >= T/2} |d̂_i − D_true,i| per coordinate [N, N·m, N·m]; "
                                  "observer_stable_error_relative: divided by lumped_disturbance_amplitude",
        ),
        seed_reported=SEED_REPORTED,
        controllers=clean,
    )
    if noise is not None:
        out["noisy"] = dict(noise=noise_info, controllers=noisy)

    if figures:
        log("figures ...")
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
        if noise is not None:
            title = (f"measurement noise σ_y = {noise_info['sigma_y'][0]:g} m, {noise_info['sigma_y'][1]:g} rad; "
                     "rates by differencing")
            fig_errors(noisy_trajs, os.path.join(out_dir, "noisy_tracking_error.png"), "tracking error, " + title)
            fig_forces(noisy_trajs, os.path.join(out_dir, "noisy_leg_forces.png"), "leg forces, " + title)
    out["timing"] = dict(per_controller=timing, wall_time_s=time.perf_counter() - t_start)
    _write_json(os.path.join(out_dir, "metrics.json"), out)
    if keep_trajectories:
        out["trajectories"] = {n: (trajs[n], D_all[n]) for n in trajs}
    out["table"] = write_tables(out_dir, clean, noisy if noise is not None else None, noise_info, horizon)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    p.add_argument("--horizon", type=float, default=4.0, help="simulated time [s] (scenario U: 4)")
    p.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    p.add_argument("--substeps", type=int, default=1, help="RK4 steps per control period")
    p.add_argument("--noise-y", type=float, nargs=3, default=list(DEFAULT_NOISE_Y), metavar=("Z", "ALPHA", "BETA"),
                   help="std of the position measurement noise [m rad rad]; rates by backward difference")
    p.add_argument("--no-noise", action="store_true", help="skip the run with measurement noise")
    p.add_argument("--noise-seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join("results", "ups_pu_comparison"))
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    log = lambda s: print(s, flush=True)
    log(f"scenario U, {args.horizon:g} s, controllers: {', '.join(args.controllers)}")
    out = run_experiment(args.out, controllers=tuple(args.controllers), horizon=args.horizon, dt=args.dt,
                         substeps=args.substeps, noise_y=None if args.no_noise else tuple(args.noise_y),
                         noise_seed=args.noise_seed, log=log)
    log("")
    log(out["table"])
    log(f"wrote {args.out}/ (metrics.json, table.md, *.png) in {out['timing']['wall_time_s']:.0f} s")


if __name__ == "__main__":
    main()
