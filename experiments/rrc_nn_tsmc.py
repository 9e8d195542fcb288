"""``python -m experiments.rrc_nn_tsmc``: seed 001's NN-TSMC simulation on scenario R (3-RRC).

    python -m experiments.rrc_nn_tsmc                        # 5 s, all five configurations
    python -m experiments.rrc_nn_tsmc --configs nn_tsmc ctc  # a subset
    python -m experiments.rrc_nn_tsmc --sign-eps 5e-4        # another boundary layer for the tanh runs

Configurations (registry defaults for robot ``"rrc"``, tuning notes in
``jaxrobot.control.nn_tsmc``), scenario R of MODELS.md §4 (5 s, home at rest,
C-joint friction unknown to the controller):

  nn_tsmc             NN-TSMC, RBF estimate f̂ of the friction Tᵀ C, adaptive K̂, sign → tanh(s/ε)
  nn_tsmc_exact_sign  the same law with the exact sign(s) (the papers' form)
  ntsmc               NTSMC: no network (f̂ ≡ 0), fixed K̂ = K̂(0) = 8 rad/s², tanh(s/ε)
  ntsmc_exact_sign    the same with the exact sign
  ctc                 computed torque, ω = 20 rad/s (no sign in the law)

Which sign mode is primary. The primary ``nn_tsmc`` and ``ntsmc`` use
``tanh(s/ε)``, ε = 1e-3 (``SIGN_EPS``): the registry defaults were tuned with it
(the damping rule of the (s, Ŵ) loop, ζ ≈ (K̂/ε) M / (2 √(Γ_w |φ|²)), contains ε),
it is the mode in which the network does what Figure 7 of the seed is about
(a ≈ 3× smaller force-estimate error than with the exact sign), and the seed
claims a chattering-free input, which the exact sign in a 1 kHz sampled loop
does not give (its torque switches every sample; see ``chattering_tv``). The
exact-sign runs are reported beside it: they are the papers' law and track
the angles ≈ 1.5× more closely (the sampled switching acts as a very high gain).

Compilation: one jitted simulation per *structure*, gains as arguments.
``ntsmc`` runs through the NN-TSMC function with Γ_w = γ_K = 0 and Ŵ(0) = 0,
which is exactly the registry's ``ntsmc`` law (f̂ = Ŵᵀφ ≡ 0, K̂ ≡ K̂(0);
equivalence tested in ``tests/test_nn_tsmc.py::test_ntsmc_is_nn_tsmc_without_adaptation``),
so five configurations need three compilations (tanh, exact sign, CTC).

Writes ``results/rrc_nn_tsmc/``:
  fig3_theta11.png, fig4_theta21.png, fig5_theta31.png
                         driving angle θ_i1 vs reference and |e| (seed Figures 3–5)
  fig6_torques.png       driving torques τ_i of the primary configurations (seed Figure 6)
  torques_sign_modes.png 0.2-s window of τ_i: tanh(s/ε) vs exact sign (chattering)
  fig7_nonideal_force.png  f̂ of nn_tsmc (and of the exact-sign run) vs the true Tᵀ C, and |f̂ − Tᵀ C|
                         (seed Figure 7)
  constraint_forces.png  ideal and non-ideal constraint forces Qc_ideal, Qc_nonideal (9,) of nn_tsmc
  constraint_residual.png  max |φ(q)| over time, every configuration (+ nn_tsmc with the projection off)
  metrics.json           ``controllers.<name>`` and ``max_constraint_residual``, definitions
  table.md               the seed's Table 2 analogue (also printed)

Definitions (also in metrics.json): e = θ1 − θ1_d of the true plant [rad]; stable
stage t ≥ T/2 (2.5 s); ``stable_max_error`` = max |e_i| there; ``rms_error`` =
RMS over the whole run; ``max_torque`` = max_t |τ_i| over the whole run (the
reaching burst of the first ≈ 20 ms included; ``max_torque_after_reaching``
from t ≥ 0.1 s); force error f̃ = f̂ − Tᵀ C(q, q̇) in the actuated coordinates
[N·m], with f̂ = ``info["d_hat"]`` and Tᵀ C = ``extras["f_nonideal_actuated"]``
at the same sample; ``force_stable_max_error`` = max |f̃_i| and
``force_rms_error`` = RMS f̃_i, both over the STABLE stage (the seed's Table 2
reports the stable stage; ``force_rms_error_whole_run`` is the other one);
``max_constraint_residual`` = max_t max_k |φ_k(q)| [m] at the sampled states.
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import json_float as _f, json_list as _l, pyplot as _plt, sci as _e
from experiments.common import to_numpy as _np, write_json as _write_json
from tuning.transforms import gains_to_json as _gains_dict
from jaxrobot import metrics as M
from jaxrobot import robots
from jaxrobot.control import registry
from jaxrobot.robots.rrc import scenario_r
from jaxrobot.sim import check_simulation, simulate

ROBOT = "rrc"
SIGN_EPS = 1e-3  # boundary layer of the primary (tuned) runs
CONFIGS = ("nn_tsmc", "nn_tsmc_exact_sign", "ntsmc", "ntsmc_exact_sign", "ctc")
PRIMARY = ("nn_tsmc", "ntsmc", "ctc")
REACHING_END = 0.1  # [s] max_torque_after_reaching and the y-ranges of the figures start here
HF_CUTOFF = 20.0  # [Hz] chattering_hf
SEED_LEVEL = 1e-2  # seed 001: angle and force errors "reach the order of 1e-2" in the stable stage

JOINTS = ("θ11", "θ21", "θ31")
COLORS = dict(nn_tsmc="tab:blue", nn_tsmc_exact_sign="tab:cyan", ntsmc="tab:green", ntsmc_exact_sign="tab:olive",
              ctc="tab:red")
STYLES = dict(nn_tsmc_exact_sign="--", ntsmc_exact_sign="--")
Q_NAMES = ("θ11", "θ12", "θ21", "θ22", "θ31", "θ32", "x", "y", "z")

SEED_REPORTED = dict(
    angle_stable_error_order=SEED_LEVEL,
    force_stable_error_order=SEED_LEVEL,
    note="seed 001 (simulation section): 'the tracking accuracy of the angle position and non-ideal constrained "
         "force reaches the order of 10^-2' in the stable stage; Table 2 (max torque and max stable-stage errors "
         "of Figures 3-7) lost its numbers; 'no chattering phenomenon in each simulation result'",
)


class Config:
    """One configuration: registry controller, structure it is simulated with, its gains."""

    def __init__(self, name: str, sign_eps: float):
        self.name = name
        exact = name.endswith("_exact_sign")
        self.registry_name = name[: -len("_exact_sign")] if exact else name
        if self.registry_name not in ("nn_tsmc", "ntsmc", "ctc"):
            raise ValueError(f"unknown configuration {name!r}; known: {list(CONFIGS)}")
        self.has_sign = self.registry_name != "ctc"
        self.sign_eps = None if (exact or not self.has_sign) else float(sign_eps)
        self.has_network = self.registry_name == "nn_tsmc"
        self.gains = robots.get(ROBOT).default_gains(self.registry_name)
        # NTSMC is simulated by the NN-TSMC function with the learning rates at zero (exactly the same law)
        self.structure = "ctc" if self.registry_name == "ctc" else "nn_tsmc"
        self.sim_gains = self.gains
        if self.registry_name == "ntsmc":
            g = self.gains
            self.sim_gains = g._replace(gamma_w=jnp.zeros_like(g.gamma_w), gamma_k=jnp.zeros_like(g.gamma_k),
                                        w0=jnp.zeros_like(g.w0))

    @property
    def sign_mode(self) -> str:
        if not self.has_sign:
            return "none (no sign in the law)"
        return "exact" if self.sign_eps is None else f"tanh(s/eps), eps = {self.sign_eps:g}"

    def validate(self) -> None:
        registry.make(self.registry_name, sign_eps=self.sign_eps).validate(self.gains)


@functools.lru_cache(maxsize=None)
def simulator(structure: str, sign_eps, config):
    """Jitted ``(gains, plant_params, model_params, state0, reference) -> Trajectory``.

    One per (structure, sign_eps, SimConfig); gains and the scenario's arrays are
    arguments, so configurations and scenarios with equal shapes share it.
    """
    controller = registry.make(structure, sign_eps=sign_eps)

    def sim(gains, plant_params, model_params, state0, reference):
        from jaxrobot.robots import rrc

        return simulate(rrc.plant, controller, gains, plant_params, model_params, state0, reference, None, config)

    return jax.jit(sim)


# --------------------------------------------------------------------------
# Metrics.


def controller_metrics(traj, cfg: Config) -> dict:
    """Metrics of one run (plain Python numbers)."""
    t, e, u = traj.t, traj.error, traj.u
    t = np.asarray(t)
    stable = np.asarray(M.stable_mask(t))
    after = t >= REACHING_END
    f_true = np.asarray(traj.extras["f_nonideal_actuated"])
    residual = np.max(np.abs(np.asarray(traj.extras["residual"])), axis=1)
    out = {
        "sign": cfg.sign_mode,
        "sign_eps": cfg.sign_eps,
        "stable_max_error": _l(M.stable_max_error(t, e)),
        "rms_error": _l(M.rms_error(e)),
        "stable_rms_error": _l(M.rms_error(np.asarray(e)[stable])),
        "max_torque": _l(M.peak(u)),
        "max_torque_after_reaching": _l(M.peak(np.asarray(u)[after])),
        "rms_torque": _l(M.rms(u)),
        "chattering_tv": _l(M.total_variation_rate(t, u)),
        "chattering_hf": _f(M.high_frequency_fraction(t, u, HF_CUTOFF)),
        "max_constraint_residual": _f(np.max(residual)),
        "nonideal_force_stable_max": _l(np.max(np.abs(f_true[stable]), axis=0)),
        "nonideal_force_stable_rms": _l(np.sqrt(np.mean(f_true[stable] ** 2, axis=0))),
        "diverged": bool(traj.diverged),
    }
    if cfg.has_network:
        f_err = np.asarray(traj.info["d_hat"]) - f_true
        out.update(force_metrics(t, f_err, np.asarray(traj.state)))
    if "k_hat" in traj.info:
        k = np.asarray(traj.info["k_hat"])
        out["k_hat_final"] = _l(k[-1])
    return out


def force_metrics(t, f_err, state) -> dict:
    """Force-estimate metrics and where the largest stable-stage error occurs."""
    stable = np.asarray(M.stable_mask(t))
    fe = np.abs(f_err[stable])
    k = int(np.argmax(np.max(fe, axis=1)))
    ts = t[stable]
    v = state[stable][:, 15:18]  # platform velocity ṗ = sliding velocities v_i = u_i·ṗ (u_i = e_i)
    return {
        "force_stable_max_error": _l(np.max(fe, axis=0)),
        "force_rms_error": _l(np.sqrt(np.mean(f_err[stable] ** 2, axis=0))),
        "force_rms_error_whole_run": _l(np.sqrt(np.mean(f_err**2, axis=0))),
        "force_error_peak_time": _f(ts[k]),
        "force_error_peak_min_sliding_speed": _f(np.min(np.abs(v[k]))),
    }


def reversal_share(traj, v_band: float, threshold: float) -> dict:
    """How much of the large stable-stage force error sits at C-joint velocity reversals.

    Counts stable-stage samples with ``max_i |f̃_i| > threshold`` and the share of
    them where some sliding speed ``|u_i·ṗ| < v_band``; also the max error away
    from those windows.
    """
    t = np.asarray(traj.t)
    stable = np.asarray(M.stable_mask(t))
    f_err = (np.asarray(traj.info["d_hat"]) - np.asarray(traj.extras["f_nonideal_actuated"]))[stable]
    v = np.abs(np.asarray(traj.state)[stable][:, 15:18])
    near = np.min(v, axis=1) < v_band
    big = np.max(np.abs(f_err), axis=1) > threshold
    away = np.max(np.abs(f_err[~near]), axis=0) if np.any(~near) else np.full(3, np.nan)
    return dict(v_band=v_band, threshold=threshold, stable_fraction_near_reversal=_f(np.mean(near)),
                large_error_samples=int(np.sum(big)),
                large_error_share_near_reversal=_f(np.mean(near[big])) if np.any(big) else None,
                force_stable_max_error_away_from_reversals=_l(away))


# --------------------------------------------------------------------------
# Table.


def _order(x) -> str:
    if x is None or not x > 0:
        return "—"
    return f"1e{int(math.floor(math.log10(x)))}"


def _vec(v, fmt="{:.1e}"):
    return " ".join("—" if x is None else fmt.format(x) for x in v)


def table2(results: dict, horizon: float) -> str:
    names = list(results)
    head = "| quantity | seed 001 | " + " | ".join(f"`{n}`" for n in names) + " |"
    rows = [head, "|---|---|" + "---|" * len(names)]

    def row(label, seed, cells):
        rows.append(f"| {label} | {seed} | " + " | ".join(cells) + " |")

    def sign_label(m):
        return "none" if m["sign_eps"] is None and m["sign"].startswith("none") else (
            "exact sign(s)" if m["sign_eps"] is None else f"tanh(s/ε), ε = {m['sign_eps']:g}")

    row("sign", "sign(s)", [sign_label(results[n]) for n in names])
    row("max \\|τ_i\\| [N·m], whole run", "lost", [_vec(results[n]["max_torque"], "{:.1f}") for n in names])
    row(f"max \\|τ_i\\| [N·m], t ≥ {REACHING_END:g} s", "—", [_vec(results[n]["max_torque_after_reaching"], "{:.1f}") for n in names])
    row("stable max \\|e_i\\| θ11, θ21, θ31 [rad]", "1e-2 order", [_vec(results[n]["stable_max_error"]) for n in names])
    row("stable max \\|f̂_i − (TᵀC)_i\\| [N·m]", "1e-2 order",
        [_vec(results[n]["force_stable_max_error"]) if "force_stable_max_error" in results[n] else "no estimate"
         for n in names])
    row("stable RMS (f̂_i − (TᵀC)_i) [N·m]", "—",
        [_vec(results[n]["force_rms_error"]) if "force_rms_error" in results[n] else "no estimate" for n in names])
    row("stable max \\|(TᵀC)_i\\| [N·m] (the force itself)", "—", [_vec(results[n]["nonideal_force_stable_max"], "{:.2f}") for n in names])
    row("total variation of τ [N·m/s], stable stage", "\"no chattering\"", [_vec(results[n]["chattering_tv"], "{:.0f}") for n in names])
    row("max \\|φ(q)\\| [m]", "—", [_e(results[n]["max_constraint_residual"]) for n in names])
    text = [f"### Scenario R ({horizon:g} s, dt = 1 ms): seed 001's Table 2 analogue", "",
            "\n".join(rows), "",
            f"Stable stage t ≥ {horizon / 2:g} s. Errors per driving angle / per actuated coordinate (1, 2, 3). "
            "Seed 001's Table 2 lost its numbers; its text gives the \"1e-2 order\" for both the angle and the "
            "force errors. Force error = network estimate f̂ minus the true non-ideal force in the actuated "
            "coordinates, Tᵀ C (C-joint friction)."]
    return "\n".join(text)


def verdict(results: dict, reversal: dict | None) -> str:
    """What reaches the seed's 1e-2 level (generated from the numbers)."""
    lines = ["", "#### Against the seed's 1e-2 level", ""]
    for n, m in results.items():
        e = max(m["stable_max_error"])
        lines.append(f"- `{n}`: worst stable angle error {e:.1e} rad (order {_order(e)}): "
                     + ("at or below the 1e-2 order." if e < 10 * SEED_LEVEL else "ABOVE the 1e-2 order."))
    for n, m in results.items():
        if "force_stable_max_error" not in m:
            continue
        fmax, frms = max(m["force_stable_max_error"]), max(m["force_rms_error"])
        size = max(m["nonideal_force_stable_rms"])
        lines.append(
            f"- `{n}` force estimate: stable-stage RMS error ≤ {frms:.3f} N·m (order {_order(frms)}; the force's own "
            f"RMS is ≤ {size:.2f} N·m), max error {fmax:.2f} N·m (order {_order(fmax)}): the 1e-2 order is "
            + ("reached by the RMS and by the max." if fmax < 10 * SEED_LEVEL else
               ("reached by the RMS, not by the max." if frms < 10 * SEED_LEVEL else "reached by neither.")))
    if reversal is not None and None not in reversal.get("rate_spacing", [None]):
        r = reversal
        lines.append(
            f"- Where `nn_tsmc`'s large force errors are: of the stable-stage samples with max_i |f̃_i| > "
            f"{r['threshold']:g} N·m ({r['large_error_samples']}), "
            f"{100 * (r['large_error_share_near_reversal'] or 0):.0f} % lie where some C joint's sliding speed is "
            f"below {r['v_band']:g} m/s (that is {100 * r['stable_fraction_near_reversal']:.0f} % of the stable "
            f"stage). This is consistent with the network's resolution: the Coulomb term f_c tanh(v/v_s) "
            f"flips by 2 f_c = 4 N over a sliding-speed change of a few v_s = 0.01 m/s, while one RBF grid "
            f"spacing in the rate inputs is {_vec(r['rate_spacing'], '{:.2f}')} rad/s of θ̇_i1, i.e. ≈ "
            f"{_vec(0.3 * np.asarray(r['rate_spacing']), '{:.2f}')} m/s of platform speed (ṗ ≈ 0.3 m · θ̇1 near "
            f"home), 3–5× the ≈ 2 v_s = 0.02 m/s over which the Coulomb term switches. "
            f"Away from those windows the max error is {_vec(r['force_stable_max_error_away_from_reversals'], '{:.2f}')} N·m.")
    return "\n".join(lines)


def write_tables(out_dir: str, results: dict, horizon: float, reversal: dict | None) -> str:
    text = table2(results, horizon) + "\n" + verdict(results, reversal) + "\n"
    with open(os.path.join(out_dir, "table.md"), "w") as f:
        f.write(text)
    return text


# --------------------------------------------------------------------------
# Figures.


def _range(x, t, pad=0.1, start=REACHING_END):
    """y-limits from the samples with t ≥ start (the reaching burst is clipped)."""
    x = np.asarray(x)[np.asarray(t) >= start]
    lo, hi = float(np.min(x)), float(np.max(x))
    span = max(hi - lo, 1e-12)
    return lo - pad * span, hi + pad * span


def fig_angle(trajs: dict, i: int, path: str, number: int) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(10, 7.5), sharex=True, gridspec_kw=dict(height_ratios=[1, 1.3]))
    tr0 = next(iter(trajs.values()))
    t = tr0.t
    ax = axes[0]
    ax.plot(t, tr0.ref.y[:, i], "k-", lw=3.0, alpha=0.35, label=f"reference {JOINTS[i]},d")
    for name, tr in trajs.items():
        ax.plot(tr.t, tr.y[:, i], color=COLORS[name], lw=1.0, ls=STYLES.get(name, "-"), label=name)
    lo, hi = float(np.min(tr0.ref.y[:, i])), float(np.max(tr0.ref.y[:, i]))
    ax.set_ylim(lo - 0.1 * (hi - lo), hi + 0.45 * (hi - lo))  # room for the legend above the curves
    ax.set_ylabel(f"{JOINTS[i]} [rad]")
    ax.set_title(f"driving angle {JOINTS[i]}: tracking and tracking error (cf. seed 001 Figure {number})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=6, loc="upper center")
    ax = axes[1]
    for name, tr in trajs.items():
        ax.semilogy(tr.t, np.maximum(np.abs(tr.error[:, i]), 1e-10), color=COLORS[name], lw=0.7,
                    ls=STYLES.get(name, "-"), label=name)
    ax.axhline(SEED_LEVEL, color="k", ls=":", lw=1.2, label="seed's 1e-2 level")
    ax.axvline(0.5 * (t[0] + t[-1]), color="0.5", ls="-.", lw=0.8, label="stable stage starts")
    ax.set_ylim(1e-8, 1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"|e| = |{JOINTS[i]} − {JOINTS[i]},d| [rad]")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, ncol=4, loc="upper center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_torques(trajs: dict, path: str) -> None:
    plt = _plt()
    names = [n for n in PRIMARY if n in trajs] or list(trajs)
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, ax in enumerate(axes):
        lo, hi = np.inf, -np.inf
        for name in names:
            tr = trajs[name]
            peak = np.max(np.abs(tr.u[:, i]))
            ax.plot(tr.t, tr.u[:, i], color=COLORS[name], lw=0.9, ls=STYLES.get(name, "-"),
                    label=f"{name} (peak {peak:.1f} N·m)")
            a, b = _range(tr.u[:, i], tr.t)
            lo, hi = min(lo, a), max(hi, b)
        ax.set_ylim(lo, hi + 0.35 * (hi - lo))
        ax.set_ylabel(f"τ on {JOINTS[i]} [N·m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=3, loc="upper right")
    axes[0].set_title(f"driving torques (cf. seed 001 Figure 6); y-axis from t ≥ {REACHING_END:g} s, "
                      "the reaching burst's peak is in the legend")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_torques_sign(trajs: dict, path: str, window=(3.0, 3.2)) -> None:
    plt = _plt()
    names = [n for n in ("nn_tsmc", "nn_tsmc_exact_sign", "ntsmc", "ntsmc_exact_sign") if n in trajs]
    if not names:
        return
    t0 = next(iter(trajs.values())).t
    if t0[-1] < window[1]:  # short runs: the last 0.2 s
        window = (max(t0[0], t0[-1] - 0.2), t0[-1])
    fig, axes = plt.subplots(3, len(names), figsize=(3.6 * len(names), 7.5), sharex=True, sharey="row", squeeze=False)
    for j, name in enumerate(names):
        tr = trajs[name]
        m = (tr.t >= window[0]) & (tr.t <= window[1])
        for i in range(3):
            ax = axes[i, j]
            ax.plot(tr.t[m], tr.u[m, i], color=COLORS[name], lw=0.6, drawstyle="steps-post")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"τ on {JOINTS[i]} [N·m]")
        tv = np.asarray(M.total_variation_rate(tr.t, tr.u))
        axes[0, j].set_title(f"{name}\nTV {_vec(tv, '{:.0f}')} N·m/s", fontsize=9)
        axes[-1, j].set_xlabel("t [s]")
    fig.suptitle(f"driving torques over {window[0]:g}–{window[1]:g} s: tanh(s/ε) vs exact sign "
                 "(TV = total variation per second over the stable stage, joints 1–3)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_force(trajs: dict, path: str) -> None:
    plt = _plt()
    names = [n for n in ("nn_tsmc", "nn_tsmc_exact_sign") if n in trajs]
    if not names:
        return
    fig, axes = plt.subplots(3, 2, figsize=(13, 8.5), sharex=True, gridspec_kw=dict(width_ratios=[1.4, 1]))
    for i in range(3):
        ax = axes[i, 0]
        main = trajs[names[0]]
        f_true = main.extras["f_nonideal_actuated"][:, i]
        ax.plot(main.t, f_true, color="red", lw=1.6, label=r"true non-ideal force $(T^\top C)_i$")
        lo, hi = _range(f_true, main.t)
        for name in names:
            tr = trajs[name]
            ax.plot(tr.t, tr.info["d_hat"][:, i], color="blue" if name == "nn_tsmc" else "tab:cyan", lw=0.8,
                    ls=STYLES.get(name, "-"), label=r"estimate $\hat f_i$, " + name)
        ax.set_ylim(lo, hi + 0.35 * (hi - lo))
        ax.set_ylabel(f"force on {JOINTS[i]} [N·m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="upper right")
        ax = axes[i, 1]
        for name in names:
            tr = trajs[name]
            err = np.abs(tr.info["d_hat"][:, i] - tr.extras["f_nonideal_actuated"][:, i])
            ax.semilogy(tr.t, np.maximum(err, 1e-8), color="blue" if name == "nn_tsmc" else "tab:cyan", lw=0.6,
                        ls=STYLES.get(name, "-"), label=name, alpha=0.9 if name == "nn_tsmc" else 0.7)
        ax.axhline(SEED_LEVEL, color="k", ls=":", lw=1.2, label="seed's 1e-2 level")
        ax.axvline(0.5 * (main.t[0] + main.t[-1]), color="0.5", ls="-.", lw=0.8)
        ax.set_ylim(1e-4, 1e2)
        ax.set_ylabel(r"$|\hat f_i - (T^\top C)_i|$" + f" on {JOINTS[i]} [N·m]")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[0, 0].set_title(f"non-ideal constraint force: estimate vs truth (cf. seed 001 Figure 7; y-axis from "
                         f"t ≥ {REACHING_END:g} s)", fontsize=10)
    axes[0, 1].set_title("estimation error (dash-dot: stable stage starts)", fontsize=10)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_constraint_forces(tr, name: str, path: str) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    for row, key, what in ((0, "Qc_ideal", "ideal"), (1, "Qc_nonideal", "non-ideal (C-joint friction)")):
        Q = tr.extras[key]
        for col, idx, unit, label in ((0, range(6), "N·m", "on the arm angles"), (1, range(6, 9), "N", "on the platform")):
            ax = axes[row, col]
            for k in idx:
                ax.plot(tr.t, Q[:, k], lw=0.8, label=Q_NAMES[k])
            lo, hi = _range(Q[:, list(idx)], tr.t)
            ax.set_ylim(lo, hi + 0.3 * (hi - lo))
            ax.set_title(f"{what} constraint force {label}", fontsize=10)
            ax.set_ylabel(f"{key} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=6 if col == 0 else 3, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Udwadia–Kalaba constraint forces in q = (θ11, θ12, θ21, θ22, θ31, θ32, x, y, z), run `{name}` "
                 f"(y-axis from t ≥ {REACHING_END:g} s)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _window_max(t, r, width: float):
    """Running max of r over consecutive windows of ``width`` seconds: (window starts, maxima)."""
    dt = float(t[1] - t[0])
    k = max(1, int(round(width / dt)))
    n = (len(r) // k) * k
    return t[:n:k], np.max(r[:n].reshape(-1, k), axis=1)


def fig_residual(trajs: dict, path: str, baumgarte_only=None, width: float = 0.02) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for name, tr in trajs.items():
        r = np.max(np.abs(tr.extras["residual"]), axis=1)
        tw, rw = _window_max(tr.t, r, width)
        ax.semilogy(tw, np.maximum(rw, 1e-20), color=COLORS[name], lw=1.0, ls=STYLES.get(name, "-"),
                    drawstyle="steps-post", label=f"{name} (max {np.max(r):.1e} m)")
    if baumgarte_only is not None:
        name, tr = baumgarte_only
        r = np.max(np.abs(tr.extras["residual"]), axis=1)
        tw, rw = _window_max(tr.t, r, width)
        ax.semilogy(tw, np.maximum(rw, 1e-20), color="k", lw=1.2, drawstyle="steps-post",
                    label=f"{name}, Baumgarte only, projection off (max {np.max(r):.1e} m)")
    ax.axhline(1e-8, color="k", ls=":", lw=1.0, label="MODELS.md drift limit 1e-8 m")
    ax.set_ylim(1e-18, 1e-4)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"max |φ_k(q)| per {1e3 * width:.0f} ms [m]")
    ax.set_title("constraint residual at the sampled states (Baumgarte α = β = 50 /s + projection after every "
                 f"control period; max over {1e3 * width:.0f}-ms windows)", fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(out_dir: str, trajs: dict, baumgarte_only=None) -> list:
    paths = []

    def p(name):
        paths.append(os.path.join(out_dir, name))
        return paths[-1]

    for i, number in enumerate((3, 4, 5)):
        fig_angle(trajs, i, p(f"fig{number}_theta{i + 1}1.png"), number)
    fig_torques(trajs, p("fig6_torques.png"))
    if any(n in trajs for n in ("nn_tsmc", "nn_tsmc_exact_sign", "ntsmc", "ntsmc_exact_sign")):
        fig_torques_sign(trajs, p("torques_sign_modes.png"))
    if any(n in trajs for n in ("nn_tsmc", "nn_tsmc_exact_sign")):
        fig_force(trajs, p("fig7_nonideal_force.png"))
    main = next((n for n in ("nn_tsmc", "nn_tsmc_exact_sign") if n in trajs), next(iter(trajs)))
    fig_constraint_forces(trajs[main], main, p("constraint_forces.png"))
    fig_residual(trajs, p("constraint_residual.png"), baumgarte_only)
    return paths


# --------------------------------------------------------------------------
# The experiment.


def run_experiment(out_dir: str, configs=CONFIGS, horizon: float = 5.0, dt: float = 1e-3, substeps: int = 1,
                   sign_eps: float = SIGN_EPS, figures: bool = True, keep_trajectories: bool = False,
                   log=print) -> dict:
    """Run scenario R for ``configs``, write figures, ``metrics.json`` and ``table.md`` into
    ``out_dir``; return the metrics dict (plus ``table``, ``figures`` (paths) and, if
    ``keep_trajectories``, ``trajectories = {name: Trajectory (numpy)}``)."""
    cfgs = [Config(name, sign_eps) for name in configs]
    os.makedirs(out_dir, exist_ok=True)
    t_start = time.perf_counter()
    sc = scenario_r(horizon=horizon, dt=dt, substeps=substeps)
    check_simulation(sc.plant, sc.plant_params, sc.model_params, sc.state0, sc.reference, sc.config)
    args = (sc.plant_params, sc.model_params, sc.state0, sc.reference)

    results, trajs, timing, compiled = {}, {}, {}, {}
    for k, cfg in enumerate(cfgs):
        cfg.validate()
        key = (cfg.structure, cfg.sign_eps)
        t0 = time.perf_counter()
        if key not in compiled:
            log(f"[{k + 1}/{len(cfgs)}] {cfg.name}: compiling {cfg.structure} (sign {cfg.sign_mode}) ...")
            compiled[key] = simulator(cfg.structure, cfg.sign_eps, sc.config).lower(cfg.sim_gains, *args).compile()
        tc = time.perf_counter()
        traj = _np(jax.block_until_ready(compiled[key](cfg.sim_gains, *args)))
        t1 = time.perf_counter()
        m = controller_metrics(traj, cfg)
        m.update(registry_name=cfg.registry_name, gains=_gains_dict(cfg.gains),
                 simulated_as=("nn_tsmc law with gamma_w = gamma_k = 0, w0 = 0 (identical to the registry's "
                               "ntsmc: f_hat = 0, K_hat = K_hat(0))") if cfg.registry_name == "ntsmc" else cfg.structure)
        results[cfg.name], trajs[cfg.name] = m, traj
        timing[cfg.name] = dict(compile_s=tc - t0, run_s=t1 - tc)
        msg = (f"[{k + 1}/{len(cfgs)}] {cfg.name:18s} sign {cfg.sign_mode}: stable max|e| "
               f"{_vec(m['stable_max_error'])} rad, max|τ| {max(m['max_torque']):.1f} N·m")
        if "force_stable_max_error" in m:
            msg += (f", force err stable max {_vec(m['force_stable_max_error'], '{:.2f}')} / RMS "
                    f"{_vec(m['force_rms_error'], '{:.3f}')} N·m")
        log(msg + f" (compile {tc - t0:.1f} s, run {t1 - tc:.1f} s)" + ("  DIVERGED" if m["diverged"] else ""))

    # The same primary run with the projection switched off (a traced parameter: same compiled function),
    # so that the residual figure shows what the Baumgarte term alone leaves.
    baumgarte_only, baumgarte_residual = None, None
    first = next((c for c in cfgs if c.name == "nn_tsmc"), cfgs[0])
    key = (first.structure, first.sign_eps)
    pp_off = sc.plant_params._replace(projection=jnp.asarray(0.0))
    tr_off = _np(jax.block_until_ready(compiled[key](first.sim_gains, pp_off, *args[1:])))
    baumgarte_residual = _f(np.max(np.abs(tr_off.extras["residual"])))
    baumgarte_only = (first.name, tr_off)
    log(f"{first.name} with the projection off (Baumgarte only): max |φ| {baumgarte_residual:.1e} m")

    reversal = None
    if "nn_tsmc" in trajs:
        reversal = reversal_share(trajs["nn_tsmc"], v_band=3 * float(sc.plant_params.v_s), threshold=0.1)
        g = next(c for c in cfgs if c.name == "nn_tsmc").gains
        c, scale = np.asarray(g.centres), np.asarray(g.in_scale)
        reversal["rate_spacing"] = [float(np.min(np.diff(np.unique(c[:, 3 + i]))) * scale[3 + i])
                                    if len(np.unique(c[:, 3 + i])) > 1 else None for i in range(3)]

    out = dict(
        scenario="R (MODELS.md §4)", robot=ROBOT,
        config=dict(horizon=horizon, dt=dt, substeps=substeps, stable_stage_start=horizon / 2,
                    primary_sign_eps=sign_eps),
        primary=[n for n in PRIMARY if n in results],
        primary_sign_mode=(f"nn_tsmc and ntsmc: tanh(s/eps), eps = {sign_eps:g}, the mode the registry defaults "
                           "were tuned with (damping of the (s, W) loop depends on eps); it gives the ~3x better "
                           "force estimate and the chattering-free torque the seed describes. *_exact_sign: the "
                           "papers' sign(s); ctc has no sign."),
        gains="jaxrobot.robots.get('rrc').default_gains(name); how they were chosen: docs/default_gains.md",
        definitions=dict(
            stable_max_error="max_{t >= T/2} |e_i|, e = theta1 - theta1_d of the true plant, per driving angle [rad]",
            rms_error="RMS of e_i over the whole run [rad]; stable_rms_error: over t >= T/2",
            max_torque="max_t |tau_i| over the whole run [N m] (reaching burst included)",
            max_torque_after_reaching=f"max |tau_i| over t >= {REACHING_END:g} s [N m]",
            force_stable_max_error="max_{t >= T/2} |f_hat_i - (T^T C)_i| [N m], f_hat = info['d_hat'], "
                                   "T^T C = extras['f_nonideal_actuated'] (C-joint friction in the actuated "
                                   "coordinates) at the same sample",
            force_rms_error="RMS of f_hat_i - (T^T C)_i over t >= T/2 [N m]; force_rms_error_whole_run: whole run",
            force_error_peak_time="time of the largest stable-stage force error [s]; "
                                  "force_error_peak_min_sliding_speed: min_i |u_i . p_dot| then [m/s]",
            nonideal_force_stable_max="max_{t >= T/2} |(T^T C)_i| [N m] (the size of what is estimated); "
                                      "nonideal_force_stable_rms: its RMS",
            chattering_tv="total variation of tau per second over t >= T/2, per joint [N m/s]",
            chattering_hf=f"fraction of the energy of d tau/dt above {HF_CUTOFF:g} Hz over t >= T/2",
            max_constraint_residual="max_t max_k |phi_k(q)| at the sampled states [m]; top level: over all "
                                    "configurations",
            k_hat_final="switching gain K_hat at the last sample [rad/s^2]",
        ),
        seed_reported=SEED_REPORTED,
        controllers=results,
        max_constraint_residual=_f(max(m["max_constraint_residual"] for m in results.values())),
        max_constraint_residual_baumgarte_only=dict(configuration=first.name, value=baumgarte_residual,
                                                    note="the same run with plant projection = 0 (Baumgarte "
                                                         "stabilisation alone); not a configuration"),
        force_error_at_reversals=reversal,
    )
    if figures:
        log("figures ...")
        out["figures"] = write_figures(out_dir, trajs, baumgarte_only)
    out["timing"] = dict(per_configuration=timing, compilations=len(compiled),
                         wall_time_s=time.perf_counter() - t_start)
    _write_json(os.path.join(out_dir, "metrics.json"), {k: v for k, v in out.items() if k != "figures"})
    out["table"] = write_tables(out_dir, results, horizon, reversal)
    if keep_trajectories:
        out["trajectories"] = trajs
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--horizon", type=float, default=5.0, help="simulated time [s] (scenario R: 5)")
    p.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    p.add_argument("--substeps", type=int, default=1, help="RK4 steps per control period")
    p.add_argument("--sign-eps", type=float, default=SIGN_EPS, help="ε of tanh(s/ε) in the non-exact runs")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--out", default=os.path.join("results", "rrc_nn_tsmc"))
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    log = lambda s: print(s, flush=True)
    log(f"scenario R, {args.horizon:g} s, configurations: {', '.join(args.configs)}")
    out = run_experiment(args.out, configs=tuple(args.configs), horizon=args.horizon, dt=args.dt,
                         substeps=args.substeps, sign_eps=args.sign_eps, figures=not args.no_figures, log=log)
    log("")
    log(out["table"])
    log(f"wrote {args.out}/ (metrics.json, table.md{', *.png' if not args.no_figures else ''}) "
        f"in {out['timing']['wall_time_s']:.0f} s ({out['timing']['compilations']} compilations)")


if __name__ == "__main__":
    main()
