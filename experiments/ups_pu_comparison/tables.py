"""The markdown tables of the scenario-U comparison (from the metrics dicts)."""
from __future__ import annotations

import os

from experiments.common import sci as _e, write_table
from experiments.ups_pu_comparison.definitions import SEED_REPORTED

DOCS = os.path.join("docs", "results", "ups_pu_comparison.md")


def fmt_time(x):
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
            fmt_time(m["convergence_time"]),
            fmt_time(m["convergence_time_1e-3"]),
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
    conv = "; ".join(f"`{n}` t(1e-4) = {fmt_time(results[n]['convergence_time'])} s, "
                     f"t(1e-3) = {fmt_time(results[n]['convergence_time_1e-3'])} s"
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


def render(clean: dict, noisy: dict | None, noise_info: dict | None, horizon: float) -> str:
    """All tables of a run (noise-free, seed's figures, noisy) as one markdown text."""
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
    return "\n".join(parts) + "\n"


def write(out_dir: str, text: str, docs: bool = False, command: str = "python -m experiments.ups_pu_comparison --docs") -> str:
    """``table.md`` in ``out_dir``; with ``docs`` also :data:`DOCS`, headed by ``command``; returns the text."""
    return write_table(out_dir, text, DOCS if docs else None,
                       title='Scenario U (3UPS/PU): the six controllers of seed 000', command=command)

