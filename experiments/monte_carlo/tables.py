"""The markdown table of ``python -m experiments.monte_carlo`` (from its metrics.json data):
one row per controller, statistics over the valid samples."""
from __future__ import annotations

import os

from experiments.common import sci, write_table

DOCS = os.path.join("docs", "results")


def _stat(block: dict, key: str) -> str:
    v = block.get(key)
    return "—" if v is None else sci(v, 2)


def _failures(block: dict) -> str:
    """Samples per first-failure code of jaxrobot.results (``results`` of the summary), e.g.
    ``workspace 3, singular 1``; "none" if every sample was OK, "—" for a run without codes."""
    counts = block.get("results")
    if counts is None:
        return "—"
    bad = [f"{name} {n}" for name, n in counts.items() if name != "ok" and n]
    return ", ".join(bad) if bad else "none"


def render(data: dict) -> str:
    """The table of one run: stable-stage error p50/p95/p99/max, chattering, peak input, counts."""
    c = data["config"]
    unit = c["u_limit_unit"]
    lines = [f"### Monte-Carlo robustness, robot `{data['robot']}`: {c['samples']} samples, horizon "
             f"{c['horizon']:g} s, {c['sign']}, {c['precision']}", "",
             f"Command: `{c['command']}`", "",
             "| controller | stable error p50 | p95 | p99 | max | chattering p50 "
             f"[{unit}/s] | peak input p95 [{unit}] | saturated time p95 | diverged | peak > {c['u_limit']:g} "
             f"{unit} | failures (first code) |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for label, s in data["controllers"].items():
        e = s["stable_error_max"]
        sat = s.get("saturated_fraction", {})
        lines.append(f"| `{label}` | {_stat(e, 'p50')} | {_stat(e, 'p95')} | {_stat(e, 'p99')} | {_stat(e, 'max')} "
                     f"| {_stat(s['chattering'], 'p50')} | {_stat(s['peak_force'], 'p95')} | {_stat(sat, 'p95')} "
                     f"| {s['n_diverged']}/{s['n_samples']} | {s['n_saturated']}/{s['n_samples']} "
                     f"| {_failures(s)} |")
    lines += ["", "Stable-stage error: max over coordinates and t ≥ T/2 of |e_i| (mixed units: "
              + data["definitions"]["stable_error_max"].split("mixed units: ")[-1]
              + "; statistics over the samples that neither diverged nor had a non-finite metric. "
              "Failures: samples per first result code (jaxrobot.results: non_finite, workspace, stroke, "
              "singular, kinematics, saturated > 5 % of the time)."]
    return "\n".join(lines) + "\n"


def write(out_dir: str, data: dict, text: str, docs: bool = False) -> str:
    """``table.md`` in ``out_dir``; with ``docs`` also ``docs/results/monte_carlo_<robot>.md``
    (with the run's command); returns the text."""
    return write_table(out_dir, text, os.path.join(DOCS, f"monte_carlo_{data['robot']}.md") if docs else None,
                       title=f"Monte-Carlo robustness: {data['robot']}", command=data["config"]["command"])
