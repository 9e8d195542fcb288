"""Gradient tuning vs random search vs CMA-ES at an equal rollout budget.

    python -m experiments.tuning_comparison [--robot ups_pu --controller hclsmc_observer]

All three methods minimise the *same* loss (``tuning.trainer.make_loss``: same
weights, same normalisation, same training batch) over the same unconstrained
parameters θ (``tuning.transforms``). Cost is counted in forward-rollout
equivalents: a black-box evaluation of the batch costs ``B`` rollouts; a
gradient iteration costs ``B × r`` where ``r`` = (time of one value-and-grad
step) / (time of one forward evaluation of the batch), *measured* in this run.
Each time a method's incumbent improves, its held-out loss (separate batch, not
counted in the budget) is recorded, giving held-out-loss-vs-rollouts curves.

Writes ``results/tuning_comparison/``: ``metrics.json`` (``methods.<name>``
with medians over seeds of ``best_loss`` (held-out) and ``rollouts_to_10pct``)
and ``loss_vs_rollouts.png``. CMA-ES is the ``cma`` package (optional extra
``compare``); without it that method is reported as skipped.
"""
from __future__ import annotations

import argparse
import os
import time

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from jaxrobot import robots
from jaxrobot.scenarios import SamplerConfig
from tuning import objective, problem as P, report, trainer, transforms
from tuning import argtypes as at  # issue #16: argparse validators


def _flatten(theta):
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    return np.asarray(flat), unravel


class Compiled:
    """The loss and one optimiser step of a problem, each compiled once and reused for
    every seed (batches and term norms are arguments, not constants)."""

    def __init__(self, problem, weights, lr, iterations):
        import optax

        cfg = trainer.TrainConfig(iterations=iterations, learning_rate=lr)
        self.opt = trainer.make_optimizer(cfg)
        loss = trainer.make_loss(problem, weights, cfg)
        self.loss = jax.jit(loss)  # (theta, batch, norms) -> (risk, per-rollout terms)

        def step(theta, state, batch, norms):
            value, grads = jax.value_and_grad(lambda th: loss(th, batch, norms)[0])(theta)
            updates, state = self.opt.update(grads, state, theta)
            return optax.apply_updates(theta, updates), state, value

        self.step = jax.jit(step)

    def norms(self, theta, batch):
        """Batch means of the raw terms at ``theta`` (non-diverged rollouts), as in the tuner."""
        ones = {k: jnp.asarray(1.0) for k in objective.TERMS}
        _, terms = self.loss(theta, batch, ones)
        ok = ~np.asarray(terms["diverged"], bool)
        out = {}
        for k in objective.TERMS:
            v = float(np.asarray(terms[k])[ok].mean()) if ok.any() else 1.0
            out[k] = jnp.asarray(v if v > 0 else 1.0)
        return out


def setup(problem, tunable, compiled, batch_size, eval_size, seed, sampler):
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(seed))
    train_batch = P.make_batch(problem, k_train, batch_size, sampler)
    eval_batch = P.make_batch(problem, k_eval, eval_size, sampler)
    theta0 = transforms.init_params(problem.base_gains, tunable, problem.constraints)
    norms = compiled.norms(theta0, train_batch)
    f_train = lambda th: compiled.loss(th, train_batch, norms)[0]
    f_eval = lambda th: compiled.loss(th, eval_batch, norms)[0]
    return theta0, train_batch, norms, f_train, f_eval


def _safe(x):
    x = float(x)
    return x if np.isfinite(x) else 1e6


def measure_gradient_cost(compiled, theta0, batch, norms, repeats=3):
    """r = time(one optimiser step: value_and_grad + update) / time(forward loss), warm medians."""
    state = compiled.opt.init(theta0)
    jax.block_until_ready(compiled.loss(theta0, batch, norms))
    jax.block_until_ready(compiled.step(theta0, state, batch, norms))
    tf, tg = [], []
    for _ in range(repeats):
        t = time.perf_counter(); jax.block_until_ready(compiled.loss(theta0, batch, norms)); tf.append(time.perf_counter() - t)
        t = time.perf_counter(); jax.block_until_ready(compiled.step(theta0, state, batch, norms)); tg.append(time.perf_counter() - t)
    return float(np.median(tg) / np.median(tf)), float(np.median(tf)), float(np.median(tg))


def run_gradient(compiled, theta0, train_batch, norms, f_eval, budget, batch_size, ratio, log):
    iters = max(1, int(budget // (batch_size * ratio)))
    theta, state = theta0, compiled.opt.init(theta0)
    curve = [(0.0, _safe(f_eval(theta)))]
    best_train = np.inf
    for i in range(iters):
        theta_prev = theta
        theta, state, value = compiled.step(theta, state, train_batch, norms)
        value = _safe(value)  # loss at theta_prev
        if value < best_train:
            best_train = value
            curve.append(((i + 1) * batch_size * ratio, _safe(f_eval(theta_prev))))
        log(f"  gradient {i + 1}/{iters} train {value:.4g}")
    curve.append((iters * batch_size * ratio, curve[-1][1]))
    return curve


def run_random_search(theta0, f_train, f_eval, budget, batch_size, sigma, seed, log):
    x0, unravel = _flatten(theta0)
    rng = np.random.default_rng(seed)
    n_eval = max(1, int(budget // batch_size))
    best, curve = _safe(f_train(unravel(jnp.asarray(x0)))), []
    best_x = x0
    curve.append((batch_size, _safe(f_eval(unravel(jnp.asarray(x0))))))
    for i in range(1, n_eval):
        x = x0 + sigma * rng.standard_normal(x0.shape)
        v = _safe(f_train(unravel(jnp.asarray(x))))
        if v < best:
            best, best_x = v, x
            curve.append(((i + 1) * batch_size, _safe(f_eval(unravel(jnp.asarray(best_x))))))
        if (i + 1) % 10 == 0:
            log(f"  random search {i + 1}/{n_eval} best train {best:.4g}")
    curve.append((n_eval * batch_size, curve[-1][1]))
    return curve


def run_cma(theta0, f_train, f_eval, budget, batch_size, sigma, seed, log):
    import cma

    x0, unravel = _flatten(theta0)
    n_eval = max(2, int(budget // batch_size))
    es = cma.CMAEvolutionStrategy(x0, sigma, {"seed": seed + 1, "verbose": -9, "maxfevals": n_eval})
    used, best, curve = 0, np.inf, []
    while used + es.popsize <= n_eval and not es.stop():
        xs = es.ask()
        vs = [_safe(f_train(unravel(jnp.asarray(x)))) for x in xs]
        es.tell(xs, vs)
        used += len(xs)
        i = int(np.argmin(vs))
        if vs[i] < best:
            best = vs[i]
            curve.append((used * batch_size, _safe(f_eval(unravel(jnp.asarray(xs[i]))))))
        log(f"  cma-es {used}/{n_eval} best train {best:.4g}")
    curve.append((used * batch_size, curve[-1][1] if curve else np.nan))
    return curve


def rollouts_to_within(curve, target):
    for r, v in curve:
        if v <= target:
            return float(r)
    return None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robot", default="ups_pu", choices=list(robots.names()))
    p.add_argument("--controller", default="hclsmc_observer")
    p.add_argument("--horizon", type=at.finite_positive_float, default=2.0, help="simulated seconds per rollout")
    p.add_argument("--batch", type=at.positive_int, default=4)
    p.add_argument("--eval-batch", type=at.positive_int, default=8)
    p.add_argument("--budget", type=at.finite_positive_float, default=400, help="forward-rollout equivalents per method and seed")
    p.add_argument("--seeds", type=at.positive_int, default=3)
    p.add_argument("--lr", type=at.finite_positive_float, default=0.05)
    p.add_argument("--sigma", type=at.finite_positive_float, default=0.3, help="search scale in log-gain space (random search, CMA-ES)")
    p.add_argument("--out", default=os.path.join("results", "tuning_comparison"))
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    os.makedirs(args.out, exist_ok=True)
    log = lambda s: print(s, flush=True)

    problem = P.named_problem(args.robot, args.controller, sign_eps=0.01,
                              scenario_kwargs=dict(horizon=args.horizon, remat="segment"))
    tunable = list(problem.tunable or sorted(problem.constraints))
    weights = objective.LossWeights(ise=1.0, stable=1.0, chatter=0.001, effort=0.01, saturation=1000.0)
    sampler = SamplerConfig(amplitude_scale=(0.5, 1.5), mismatch=0.1, initial_error=0.01)
    import importlib.util

    if importlib.util.find_spec("cma") is not None:  # optional extra
        methods = ["gradient", "random_search", "cma_es"]
    else:
        methods = ["gradient", "random_search"]
        log("cma not installed (pip install '.[compare]'): CMA-ES skipped")

    curves = {m: [] for m in methods}
    ratios, t0 = [], time.perf_counter()
    # One compilation for all seeds; the cosine schedule spans budget/B steps (the most
    # iterations the budget could buy), so it does not depend on the measured cost.
    compiled = Compiled(problem, weights, args.lr, iterations=max(1, int(args.budget // args.batch)))
    for seed in range(args.seeds):
        log(f"seed {seed}: setting up (batch {args.batch}, held-out {args.eval_batch}, horizon {args.horizon} s)")
        theta0, train_batch, norms, f_train, f_eval = setup(
            problem, tunable, compiled, args.batch, args.eval_batch, seed, sampler)
        ratio, tf, tg = measure_gradient_cost(compiled, theta0, train_batch, norms)
        ratios.append(dict(seed=seed, ratio=ratio, forward_s=tf, step_s=tg))
        log(f"  measured: one gradient step = {ratio:.2f} forward rollouts of the batch")
        curves["gradient"].append(run_gradient(compiled, theta0, train_batch, norms, f_eval, args.budget,
                                               args.batch, ratio, log))
        curves["random_search"].append(run_random_search(theta0, f_train, f_eval, args.budget, args.batch,
                                                         args.sigma, seed, log))
        if "cma_es" in curves:
            curves["cma_es"].append(run_cma(theta0, f_train, f_eval, args.budget, args.batch, args.sigma, seed, log))

    best_any = min(v for m in curves for c in curves[m] for _, v in c if np.isfinite(v))
    target = 1.1 * best_any
    results = {}
    for m, cs in curves.items():
        best = [min(v for _, v in c) for c in cs]
        r10 = [rollouts_to_within(c, target) for c in cs]
        reached = [r for r in r10 if r is not None]
        results[m] = dict(
            best_loss=float(np.median(best)),
            rollouts_to_10pct=(float(np.median([r if r is not None else np.inf for r in r10]))
                               if len(reached) * 2 > len(r10) else None),
            per_seed=dict(best_loss=best, rollouts_to_10pct=r10),
        )
    report.write_json(os.path.join(args.out, "metrics.json"), dict(
        robot=args.robot, controller=args.controller, tunable=tunable, horizon=args.horizon,
        batch=args.batch, eval_batch=args.eval_batch, budget_rollouts=args.budget, seeds=args.seeds,
        loss_weights=weights._asdict(), best_loss_any_method=best_any, methods=results,
        curves={m: [[list(map(float, pt)) for pt in c] for c in cs] for m, cs in curves.items()},
        timing=dict(gradient_cost=ratios, wall_time_s=time.perf_counter() - t0),
    ))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    colors = dict(gradient="tab:blue", random_search="tab:orange", cma_es="tab:green")
    for m, cs in curves.items():
        for i, c in enumerate(cs):
            r, v = np.array(c).T
            ax.step(r, v, where="post", color=colors[m], alpha=0.8, label=m if i == 0 else None)
    ax.axhline(target, color="k", ls=":", label="within 10% of best")
    ax.set_yscale("log")
    ax.set_xlabel("rollouts (forward-rollout equivalents)")
    ax.set_ylabel("held-out loss of incumbent")
    ax.set_title(f"{args.controller} on {args.robot}: {args.seeds} seeds, equal budget")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "loss_vs_rollouts.png"), dpi=120)
    for m, r in results.items():
        log(f"{m:14s} median best held-out loss {r['best_loss']:.4g}, rollouts to 10%: {r['rollouts_to_10pct']}")
    log(f"wrote {args.out}/")


if __name__ == "__main__":
    main()
