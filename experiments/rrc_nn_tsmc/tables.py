"""The markdown table of the scenario-R reproduction (seed 001's Table 2 analogue) and the
verdict against the seed's 1e-2 level, generated from the metrics dicts."""
from __future__ import annotations

import math
import os

import numpy as np

from experiments.common import sci as _e, write_table
from experiments.rrc_nn_tsmc.definitions import REACHING_END, SEED_LEVEL

DOCS = os.path.join("docs", "results", "rrc_nn_tsmc.md")


def _order(x) -> str:
    if x is None or not x > 0:
        return "—"
    return f"1e{int(math.floor(math.log10(x)))}"


def vec(v, fmt="{:.1e}"):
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
    row("max \\|τ_i\\| [N·m], whole run", "lost", [vec(results[n]["max_torque"], "{:.1f}") for n in names])
    row(f"max \\|τ_i\\| [N·m], t ≥ {REACHING_END:g} s", "—", [vec(results[n]["max_torque_after_reaching"], "{:.1f}") for n in names])
    row("stable max \\|e_i\\| θ11, θ21, θ31 [rad]", "1e-2 order", [vec(results[n]["stable_max_error"]) for n in names])
    row("stable max \\|f̂_i − (TᵀC)_i\\| [N·m]", "1e-2 order",
        [vec(results[n]["force_stable_max_error"]) if "force_stable_max_error" in results[n] else "no estimate"
         for n in names])
    row("stable RMS (f̂_i − (TᵀC)_i) [N·m]", "—",
        [vec(results[n]["force_rms_error"]) if "force_rms_error" in results[n] else "no estimate" for n in names])
    row("stable max \\|(TᵀC)_i\\| [N·m] (the force itself)", "—", [vec(results[n]["nonideal_force_stable_max"], "{:.2f}") for n in names])
    row("total variation of τ [N·m/s], stable stage", "\"no chattering\"", [vec(results[n]["chattering_tv"], "{:.0f}") for n in names])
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
            f"spacing in the rate inputs is {vec(r['rate_spacing'], '{:.2f}')} rad/s of θ̇_i1, i.e. ≈ "
            f"{vec(0.3 * np.asarray(r['rate_spacing']), '{:.2f}')} m/s of platform speed (ṗ ≈ 0.3 m · θ̇1 near "
            f"home), 3–5× the ≈ 2 v_s = 0.02 m/s over which the Coulomb term switches. "
            f"Away from those windows the max error is {vec(r['force_stable_max_error_away_from_reversals'], '{:.2f}')} N·m.")
    return "\n".join(lines)


def render(results: dict, horizon: float, reversal: dict | None) -> str:
    """Table 2 analogue and the verdict, one markdown text."""
    return table2(results, horizon) + "\n" + verdict(results, reversal) + "\n"


def write(out_dir: str, text: str, docs: bool = False, command: str = "python -m experiments.rrc_nn_tsmc --docs") -> str:
    """``table.md`` in ``out_dir``; with ``docs`` also :data:`DOCS`, headed by ``command``; returns the text."""
    return write_table(out_dir, text, DOCS if docs else None,
                       title="Scenario R (3-RRC): seed 001's NN-TSMC simulation", command=command)

