"""``python -m tuning``: tune a controller's gains on a robot's reference scenario.

    python -m tuning --robot ups_pu --controller hclsmc_observer
    python -m tuning --robot rrc --controller nn_tsmc --iterations 60
    python -m tuning ... --resume          # continue an interrupted run

Writes ``results/tuning/<robot>-<controller>/``: ``tuned_gains.json``,
``metrics.json`` (held-out ``before``/``after``), ``loss_curve.png``,
``errors_before_after.png`` and ``checkpoint.npz``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

from jaxrobot import robots
from jaxrobot.scenarios import SamplerConfig
from tuning import objective, problem as P, report, trainer, transforms


def parse_weights(text: str) -> objective.LossWeights:
    """``"ise=1,stable=1,chatter=0.01"`` -> LossWeights (unnamed terms keep defaults)."""
    w = objective.LossWeights()
    if not text:
        return w
    for item in text.split(","):
        if "=" not in item:
            raise ValueError(f"loss weight {item!r} must look like name=value")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in w._fields:
            raise ValueError(f"unknown loss weight {k!r}; known: {list(w._fields)}")
        try:
            value = float(v)
        except ValueError:
            raise ValueError(f"loss weight {k!r} must be a number, got {v!r}") from None
        w = w._replace(**{k: value})
    objective.check_weights(w)
    return w


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tuning", description=__doc__.split("\n")[0])
    p.add_argument("--robot", default="ups_pu", help=f"one of {list(robots.names())}")
    p.add_argument("--controller", default="hclsmc_observer", help="a jaxrobot.control.registry name")
    p.add_argument("--tune", default="", help="comma-separated gains to tune (default: the registry's default_tunable)")
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--batch", type=int, default=8, help="training rollouts per iteration")
    p.add_argument("--eval-batch", type=int, default=32, help="held-out rollouts")
    p.add_argument("--lr", type=float, default=0.05)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--weights", default="ise=1,stable=1,chatter=0.001,effort=0.01,saturation=1000",
                   help="loss weights name=value (ise, stable, chatter, effort: normalised by the starting "
                        "gains' values; saturation: excess over the actuator limit; diverged)")
    p.add_argument("--risk", default="mean", choices=["mean", "cvar"])
    p.add_argument("--alpha", type=float, default=0.9, help="CVaR level")
    p.add_argument("--horizon", type=float, default=None, help="simulated seconds (default: the scenario's)")
    p.add_argument("--train-horizon", type=float, default=None,
                   help="truncated training horizon [s] (evaluation keeps the full horizon)")
    p.add_argument("--mismatch", type=float, default=0.1, help="true inertia × U(1±m) in the batches")
    p.add_argument("--sign-eps", type=float, default=1e-3, help="tanh(s/eps) smoothing of sign; 0 = exact")
    p.add_argument("--remat", default="segment", choices=["none", "step", "segment"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint-every", type=int, default=5)
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument("--out", default=None, help="output folder (default results/tuning/<robot>-<controller>)")
    p.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    p.add_argument("--cache-dir", default=os.path.join(os.path.expanduser("~"), ".cache", "jaxrobot", "xla"),
                   help="persistent XLA compilation cache (a resumed or repeated run skips compiling); '' disables")
    return p


def enable_compilation_cache(path: str) -> None:
    """Compiling a closed-loop gradient takes minutes on a small CPU: keep the result on disk."""
    if path:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    enable_compilation_cache(args.cache_dir)
    weights = parse_weights(args.weights)
    if args.batch < 1 or args.eval_batch < 1:
        raise ValueError("--batch and --eval-batch must be >= 1")
    spec = robots.get(args.robot)
    out = args.out or os.path.join("results", "tuning", f"{args.robot}-{args.controller}")
    os.makedirs(out, exist_ok=True)
    sign_eps = None if args.sign_eps == 0 else args.sign_eps
    remat = None if args.remat == "none" else args.remat
    sc_kwargs = dict(remat=remat)
    if args.horizon:
        sc_kwargs["horizon"] = args.horizon
    eval_problem = P.named_problem(args.robot, args.controller, sign_eps=sign_eps, scenario_kwargs=sc_kwargs)
    train_kwargs = dict(sc_kwargs, horizon=args.train_horizon) if args.train_horizon else sc_kwargs
    train_problem = P.named_problem(args.robot, args.controller, sign_eps=sign_eps, scenario_kwargs=train_kwargs)
    tunable = [s for s in args.tune.split(",") if s] or list(train_problem.tunable or sorted(train_problem.constraints))
    transforms.check_tunable(train_problem.base_gains, tunable, train_problem.constraints)

    sampler = SamplerConfig(amplitude_scale=(0.5, 1.5), mismatch=args.mismatch,
                            initial_error=spec.initial_error)
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(args.seed))
    train_batch = P.make_batch(train_problem, k_train, args.batch, sampler)
    eval_batch = P.make_batch(eval_problem, k_eval, args.eval_batch, sampler)
    cfg = trainer.TrainConfig(iterations=args.iterations, learning_rate=args.lr, clip_norm=args.clip,
                              risk=args.risk, alpha=args.alpha, checkpoint_every=args.checkpoint_every)
    description = dict(robot=args.robot, controller=args.controller, batch=args.batch, seed=args.seed,
                       horizon=args.horizon, train_horizon=args.train_horizon, mismatch=args.mismatch,
                       sign_eps=sign_eps, remat=remat, float32=args.float32)
    print(f"tuning {args.controller} on {args.robot}: gains {tunable}, batch {args.batch}, "
          f"{args.iterations} iterations, sign {'exact' if sign_eps is None else f'tanh(s/{sign_eps})'}", flush=True)

    t_start = time.perf_counter()
    print("evaluating the hand-tuned gains on the held-out batch ...", flush=True)
    before_trajs = report.rollouts(eval_problem, eval_problem.base_gains, eval_batch)
    before = report.summarize(before_trajs)

    # Measured cost of one forward rollout of the training batch (compiled, warm).
    fwd = jax.jit(lambda g, b: P.rollout_batch(train_problem, g, b).u)
    fwd(train_problem.base_gains, train_batch).block_until_ready()
    ts = time.perf_counter()
    fwd(train_problem.base_gains, train_batch).block_until_ready()
    forward_s = time.perf_counter() - ts

    gains, state, info = trainer.train(
        train_problem, tunable, train_batch, weights, cfg,
        checkpoint_path=os.path.join(out, "checkpoint.npz"), resume=args.resume, run_description=description)
    iteration_s = (info["wall_time_s"] - (info["first_iteration_s"] or 0.0)) / max(len(state.history) - 1, 1)

    print("evaluating the tuned gains on the held-out batch ...", flush=True)
    after_trajs = report.rollouts(eval_problem, gains, eval_batch)
    after = report.summarize(after_trajs)

    report.write_json(os.path.join(out, "tuned_gains.json"), dict(
        robot=args.robot, controller=args.controller, gains=transforms.gains_to_json(gains),
        tuned=tunable, sign_eps=sign_eps))
    ratio = iteration_s / forward_s if forward_s > 0 else None
    report.write_json(os.path.join(out, "metrics.json"), dict(
        robot=args.robot, controller=args.controller, config=description, tuned_gains=tunable,
        sign="exact" if sign_eps is None else f"tanh(s/{sign_eps})",
        before=before, after=after,
        peak_force=dict(before=float(np.abs(np.asarray(before_trajs.u)).max()),
                        after=float(np.abs(np.asarray(after_trajs.u)).max())),
        rollouts=int(state.step * args.batch),
        rollouts_forward_equivalent=None if ratio is None else float(state.step * args.batch * ratio),
        iteration_cost_over_forward=ratio,
        skipped_nonfinite_gradients=state.skipped,
        final_training_risk=state.history[-1] if state.history else None,
        loss_history=state.history,
        wall_time_s=time.perf_counter() - t_start,
        timing=dict(forward_rollout_batch_s=forward_s, iteration_s=iteration_s,
                    first_iteration_s=info["first_iteration_s"]),
    ))
    title = f"{args.controller} on {args.robot}"
    report.plot_loss(state.history, os.path.join(out, "loss_curve.png"), title)
    units = tuple(f"[{u}]" for u in spec.coordinate_units)
    report.plot_before_after(before_trajs, after_trajs, os.path.join(out, "errors_before_after.png"),
                             f"{title}: held-out |e| before vs after tuning", units)
    print(f"before: mean stable error {before['mean_stable_error']:.3e}, p95 {before['p95_stable_error']:.3e}")
    print(f"after:  mean stable error {after['mean_stable_error']:.3e}, p95 {after['p95_stable_error']:.3e}")
    print(f"one iteration = {ratio:.2f} × a forward rollout of the batch; wrote {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
