"""Cost of the per-step health hook (issue #16): the same closed loop with the robot's
``Plant.health`` and with ``jaxrobot.results.all_fine``, compiled once each, timed
alternately in one process (median of ``--repeats``).

    python -m experiments.benchmarks.health_cost --robot ups_pu --controller hclsmc_observer --batch 1024
    python -m experiments.benchmarks.health_cost --robot rrc --controller nn_tsmc --batch 256 --horizon 0.1

Prints robot-steps/s with and without the hook and the machine's load average;
writes ``results/health_cost/<robot>.json``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from experiments.common import write_json
from tuning import argtypes as at


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmarks.health_cost", description=__doc__.split("\n")[0])
    p.add_argument("--robot", default="ups_pu")
    p.add_argument("--controller", default="hclsmc_observer")
    p.add_argument("--batch", type=at.positive_int, default=1024, help="vmapped rollouts")
    p.add_argument("--horizon", type=at.finite_positive_float, default=0.2, help="simulated seconds [s]")
    p.add_argument("--repeats", type=at.positive_int, default=5, help="timed calls per variant")
    p.add_argument("--float64", action="store_true", help="time in float64 (default float32)")
    p.add_argument("--out", type=at.output_dir, default=os.path.join("results", "health_cost"))
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", args.float64)
    import jax.numpy as jnp
    import numpy as np

    from jaxrobot import results, robots
    from jaxrobot.control import registry
    from jaxrobot.sim import simulate

    spec = robots.get(args.robot)
    sc = spec.scenario(horizon=args.horizon)
    ctrl, gains = registry.make(args.controller), spec.default_gains(args.controller)
    dtype = jnp.float64 if args.float64 else jnp.float32

    def make(plant):
        def one(s0):
            return simulate(plant, ctrl, gains, sc.plant_params, sc.model_params, s0, sc.reference,
                            sc.disturbance, sc.config).y[-1]
        return jax.jit(jax.vmap(one))

    s0 = jnp.tile(sc.state0.astype(dtype), (args.batch, 1))
    fns = {"with_health": make(sc.plant), "without_health": make(sc.plant._replace(health=results.all_fine))}
    for f in fns.values():
        f(s0).block_until_ready()
    times = {k: [] for k in fns}
    load0 = os.getloadavg()
    for _ in range(args.repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f(s0).block_until_ready()
            times[k].append(time.perf_counter() - t0)
    steps = args.batch * sc.config.n_steps
    out = dict(robot=args.robot, controller=args.controller, batch=args.batch, steps=sc.config.n_steps,
               dtype=str(np.dtype(dtype)), load_before=list(load0), load_after=list(os.getloadavg()))
    for k, v in times.items():
        med = float(np.median(v))
        out[k] = dict(median_s=med, robot_steps_per_s=steps / med, walls=v)
        print(f"{args.robot} {args.controller} {k}: {med:.3f} s, {steps / med:.3g} robot-steps/s "
              f"(batch {args.batch} x {sc.config.n_steps} steps, {out['dtype']})")
    print(f"load average {load0[0]:.1f} -> {out['load_after'][0]:.1f}")
    write_json(os.path.join(args.out, f"{args.robot}.json"), out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
