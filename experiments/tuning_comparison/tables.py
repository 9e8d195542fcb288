"""The markdown tables of ``python -m experiments.tuning_comparison`` (table.md, and with
``--docs`` docs/results/tuning_comparison.md)."""
from __future__ import annotations

from experiments.common import write_table


def _num(x, fmt="{:.4g}"):
    return "—" if x is None else fmt.format(x)


def _r10(x):
    return "never" if x is None else f"{x:.0f}"


def problem_table(name: str, p: dict, read_offs) -> str:
    methods = list(next(iter(p["budgets"].values()))["methods"])
    head = "| method | " + " | ".join(f"held-out @ {b:g} | to 10 % @ {b:g}" for b in read_offs) + " |"
    sep = "|---|" + "---|---|" * len(read_offs)
    rows = [head, sep]
    for m in methods:
        cells = []
        for b in read_offs:
            e = p["budgets"][f"{b:g}"]["methods"][m]
            cells += [_num(e["best_heldout_loss"]), f"{_r10(e['rollouts_to_10pct'])} ({e['seeds_within_10pct']}/"
                      f"{len(e['per_seed']['best_heldout_loss'])})"]
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    g = p.get("goal")
    ratio = p["gradient_cost"]["ratio_per_seed"]
    lines = [f"### {name}: {p['description']}", "",
             f"{p['n_parameters']} parameters ({p['dimension']}-dimensional), gradient mode {p['grad_mode']}, "
             f"horizon {p['horizon']:g} s, training batch {p['batch']}, held-out batch {p['eval_batch']}, "
             f"CMA-ES population (and black-box chunk) {p['popsize']}.", ""]
    if ratio:
        lines += [f"Measured cost of one value-and-gradient r = {', '.join(f'{r:.1f}' for r in ratio)} forward "
                  f"evaluations of the batch (per seed).", ""]
    lines += rows + [""]
    fails = p["failures"]
    lines += ["Failures over the whole run (sum over seeds): " + "; ".join(
        f"{m}: {sum(v['evaluations'])} evaluations, {sum(v['diverged'])} with a diverged rollout, "
        f"{sum(v['nonfinite'])} non-finite" + (f", {sum(v['nonfinite_gradients'])} non-finite gradients"
                                               if sum(v['gradients']) else "")
        for m, v in fails.items()) + ".", ""]
    if g:
        lines += [f"Goal (gradient within 10 % with ≤ {g['required_fraction_of_cma_es']:.2g} × CMA-ES's rollouts): "
                  f"gradient {_r10(g['gradient_rollouts_to_10pct'])}, CMA-ES {_r10(g['cma_es_rollouts_to_10pct'])}"
                  + ("" if g["fraction"] is None else f" (ratio {g['fraction']:.2f})")
                  + f" — **{'met' if g['met'] else 'not met'}**.", ""]
    return "\n".join(lines)


def write(metrics: dict, out: str, docs_path: str | None, command: str) -> str:
    cfg = metrics["config"]
    reads = cfg["read_offs"]
    text = [f"Median over {cfg['seeds']} seeds of the held-out loss of each method's incumbent chosen by TRAINING "
            "loss after spending B forward-rollout equivalents (lower is better), and the rollouts it took to get "
            "within 10 % of the best held-out loss any method reaches on that seed (median; never = not within "
            "the budget on most seeds; in brackets the seeds that got there).", ""]
    for name, p in metrics["problems"].items():
        text.append(problem_table(name, p, reads))
    return write_table(out, "\n".join(text), docs_path, "Tuning comparison: gradient vs CMA-ES, random search, TPE",
                       command)
