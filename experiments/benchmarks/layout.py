"""``python -m experiments.benchmarks.layout``: the open-loop 3UPS/PU plant in three batch layouts.

Does the batch's place in memory limit the plant? Under ``vmap`` a batched entry is
``(B,)``, contiguous, but every assembled vector is ``(B, k)``: the batch is the major axis and
assembling a rollout's entries is a concatenation along the minor one (the RK4 stage kernels
that end in it compile to scalar code, ``docs/results/performance.md`` §12). Rows, each
``N`` RK4 steps of the scenario-U plant (3UPS/PU, float32 by default) from the Monte-Carlo
sampler's perturbed robots and initial states, at the leg forces that hold each robot still:

``vmap``
    ``vmap`` of a ``lax.scan`` over ``ups_pu.dynamics``, as the simulator batches rollouts
    (state ``(B, 6)``, batch major);
``vmap_minor``
    ``lax.scan`` of ``vmap(step, in_axes=-1, out_axes=-1)``: the scan carries ``(6, B)``, but
    ``vmap``'s batching rules move the batch back to the front inside the step (concatenation,
    ``dot_general``), so XLA adds transposes;
``soa``
    no ``vmap``: the same model code (``ups_pu._forward_dynamics``, written on entries) called
    on arrays with a trailing batch axis, state ``(6, B)`` throughout (structure of arrays);
    every concatenation is along the major axis.

Timings in one process, interleaved, after a warm call, with the simulator's compile options.
Each layout runs the way the benchmark's sharded throughput row runs a batch
(``--host-devices auto``: one CPU device per core, ``shard_map`` over the rollouts, each device
its share in ``lax.map`` chunks of ``--chunk``); ``--host-devices 1``: one device, whose kernels XLA
splits over its intra-op pool, the whole batch at once. Also counted, from the
optimised HLO: kernels per scan step and arithmetic operations per scan step (XLA:CPU
duplicates cheap producers into every consumer kernel; the traced count is the jaxpr's).

    python -m experiments.benchmarks.layout
    python -m experiments.benchmarks.layout --batches 256,1024 --steps 200 --repeats 9

Writes ``results/layout/metrics.json`` and ``results/layout/layout.png`` and prints the table.
"""
from __future__ import annotations

import argparse
import collections
import os
import re

from experiments.benchmarks.closed_loop import sharded_chunk
from experiments.benchmarks.harness import hlo_counts, interleaved, max_rel_diff, report
from tuning import argtypes as at

LAYOUTS = ("vmap", "vmap_minor", "soa")
ARITHMETIC = ("multiply", "add", "subtract", "divide", "negate", "rsqrt", "sqrt", "sine", "cosine", "tanh",
              "exponential", "select", "compare", "maximum", "minimum", "clamp", "abs", "power", "log")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmarks.layout", description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=at.int_list(), default=(8, 64, 512, 1024, 4096),
                   help="comma list of batch sizes; default %(default)s")
    p.add_argument("--steps", type=at.positive_int, default=100, help="RK4 steps per rollout; default %(default)s")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--chunk", type=at.positive_int, default=256,
                   help="rollouts per lax.map chunk on each device (sharded); default %(default)s")
    p.add_argument("--host-devices", type=at.host_devices, default="auto",
                   help="CPU devices ('auto' = one per core; 1 = one device, no chunks); default %(default)s")
    p.add_argument("--repeats", type=at.positive_int, default=7, help="interleaved timed rounds; default %(default)s")
    p.add_argument("--out", type=at.output_dir, default=os.path.join("results", "layout"))
    return p


def arithmetic_ops(hlo_text: str) -> int:
    """Arithmetic instructions in an optimised HLO module (fused computations included, each once)."""
    ops = collections.Counter(re.findall(r"=\s*\S+\s+([a-z\-]+)\(", hlo_text))
    return int(sum(ops[k] for k in ARITHMETIC))


def plant_inputs(batch: int, dtype):
    """``(params, x0, u)`` of ``batch`` perturbed scenario-U robots, leaves (B, ...): the sampler's
    robots and initial states (``tuning.problem.make_batch``), u = the leg forces that hold each still."""
    import jax
    import jax.numpy as jnp

    from jaxrobot.robots import ups_pu
    from jaxrobot.scenarios import SamplerConfig
    from tuning import problem as P

    pr = P.named_problem("ups_pu", "hclsmc_observer", scenario_kwargs=dict(horizon=0.01))
    b = P.make_batch(pr, jax.random.PRNGKey(batch), batch, SamplerConfig())
    cast = lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a
    params = jax.tree_util.tree_map(cast, P.full_params(b))
    x0 = b.state0.astype(dtype)
    u = jax.vmap(lambda p, s: ups_pu.static_leg_forces(p, s[:3]))(params, x0)
    return params, x0, u, float(pr.scenario.config.dt)


def rollouts(layout: str, n_steps: int, dt: float):
    """``run(params, x0, u) -> (B, 6)`` final states after ``n_steps`` RK4 steps, in ``layout``."""
    import jax
    import jax.numpy as jnp

    from jaxrobot.robots import ups_pu
    from jaxrobot.sim import rk4_step

    def step(p, x, u):
        return rk4_step(lambda t, s: ups_pu.dynamics(p, s, u, jnp.zeros_like(u)), x, 0.0, dt)

    def soa_dynamics(p, s, u):  # s (6, B), u (3, B), p leaves (..., B)
        return jnp.concatenate([s[3:], ups_pu._forward_dynamics(p, s[:3], s[3:], u, None)], axis=0)

    minor = lambda a: jnp.moveaxis(a, 0, -1)
    if layout == "vmap":
        def run(p, x0, u):
            def one(p, x, u):
                return jax.lax.scan(lambda x, _: (step(p, x, u), None), x, None, length=n_steps)[0]
            return jax.vmap(one)(p, x0, u)
    elif layout == "vmap_minor":
        def run(p, x0, u):
            f = jax.vmap(step, in_axes=-1, out_axes=-1)
            pT, uT = jax.tree_util.tree_map(minor, p), u.T
            return jax.lax.scan(lambda x, _: (f(pT, x, uT), None), x0.T, None, length=n_steps)[0].T
    elif layout == "soa":
        def run(p, x0, u):
            pT, uT = jax.tree_util.tree_map(minor, p), u.T
            f = lambda t, s: soa_dynamics(pT, s, uT)
            return jax.lax.scan(lambda x, _: (rk4_step(f, x, 0.0, dt), None), x0.T, None, length=n_steps)[0].T
    else:
        raise ValueError(f"unknown layout {layout!r}; known: {LAYOUTS}")
    return run


def over_devices(run, n_devices: int, chunk: int):
    """``run`` with the batch split over ``n_devices`` CPU devices (``shard_map``), each device's
    share in ``lax.map`` chunks of ``chunk`` rollouts (as the throughput row's sharded layout;
    ``chunk`` from ``closed_loop.sharded_chunk``); ``run`` itself on one device."""
    import jax
    from jax.sharding import PartitionSpec

    from jaxrobot import montecarlo as mc

    if n_devices == 1:
        return run

    def local(p, x0, u):
        n = x0.shape[0]
        split = lambda a: a.reshape((n // chunk, chunk) + a.shape[1:])
        out = jax.lax.map(lambda a: run(*a), jax.tree_util.tree_map(split, (p, x0, u)))
        return out.reshape((n,) + out.shape[2:])

    spec = PartitionSpec(mc.AXIS)
    return jax.shard_map(local, mesh=mc.make_mesh(), in_specs=(spec, spec, spec), out_specs=spec, check_vma=False)


def traced_ops_per_derivative(params, x0, u) -> int:
    """Arithmetic equations in the jaxpr of one robot's state derivative."""
    import jax
    import jax.numpy as jnp

    from jaxrobot.robots import ups_pu

    one = jax.tree_util.tree_map(lambda a: a[0], params)
    jp = jax.make_jaxpr(lambda p, s, v: ups_pu.dynamics(p, s, v, jnp.zeros_like(v)))(one, x0[0], u[0])
    names = {"mul", "add", "sub", "div", "neg", "rsqrt", "sqrt", "sin", "cos", "integer_pow", "select_n", "max", "min"}

    def count(jaxpr) -> int:  # custom_jvp bodies (linalg.cos_sin) included, each once
        n = 0
        for e in jaxpr.eqns:
            n += e.primitive.name in names
            for v in e.params.values():
                inner = getattr(v, "jaxpr", v)
                if hasattr(inner, "eqns"):
                    n += count(inner)
        return n

    return count(jp.jaxpr)


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    from jaxrobot import montecarlo as mc

    mc.force_host_devices(args.host_devices)  # before JAX's backend starts
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jax.numpy as jnp

    from jaxrobot import sim

    dtype = jnp.dtype(args.dtype)
    opts = sim.compiler_options()
    load_before = os.getloadavg()
    calls, hlo, inputs = {}, {}, {}
    n_dev = len(jax.devices())
    mesh = mc.make_mesh() if n_dev > 1 else None
    chunks = {}
    for B in args.batches:
        chunks[B] = sharded_chunk(B, n_dev, args.chunk) if n_dev > 1 else None
        if n_dev > 1 and chunks[B] is None:
            raise SystemExit(f"batch {B} does not split into {n_dev} devices × chunks of {args.chunk}")
        params, x0, u, dt = inputs[B] = plant_inputs(B, dtype)
        placed = tuple(mc.shard(a, mesh) for a in (params, x0, u))
        for layout in LAYOUTS:
            run = over_devices(rollouts(layout, args.steps, dt), n_dev, chunks[B])
            compiled = jax.jit(run).lower(*placed).compile(compiler_options=opts)
            calls[(B, layout)] = (compiled, placed)
            counts = hlo_counts(compiled)
            hlo[(B, layout)] = dict(body_kernels=counts["body_kernels"], arithmetic_ops=arithmetic_ops(compiled.as_text()))
        print(f"compiled batch {B}", flush=True)
    traced = traced_ops_per_derivative(*inputs[args.batches[0]][:3])
    out = {k: jax.block_until_ready(c(*a)) for k, (c, a) in calls.items()}
    wall, cpu = interleaved(calls, args.repeats)
    rows = []
    for B in args.batches:
        med = {l: float(np.median(wall[(B, l)])) for l in LAYOUTS}
        row = dict(batch=B, n_steps=args.steps, devices=n_dev, chunk=chunks[B],
                   finite=bool(jnp.all(jnp.isfinite(out[(B, "vmap")]))))
        for l in LAYOUTS:
            cpu_med = float(np.median(cpu[(B, l)]))
            row[l] = dict(wall_median_s=med[l], wall_min_s=float(min(wall[(B, l)])), cpu_median_s=cpu_med,
                          steps_per_s=B * args.steps / med[l], steps_per_cpu_s=B * args.steps / cpu_med,
                          cores_busy=cpu_med / med[l], speedup_over_vmap=med["vmap"] / med[l],
                          max_rel_diff_to_vmap=max_rel_diff(out[(B, l)], out[(B, "vmap")]), **hlo[(B, l)])
        rows.append(row)
    metrics = dict(dtype=args.dtype, n_steps=args.steps, devices=n_dev, chunk=args.chunk, compiler_options=opts,
                   traced_arithmetic_per_derivative=traced, rows=rows, load_before=load_before,
                   load_after=os.getloadavg())
    where = f"{n_dev} CPU devices, chunks of {args.chunk}" if n_dev > 1 else "one CPU device"
    lines = [f"open-loop 3UPS/PU plant, RK4, {args.dtype}, {args.steps} steps, {where}; {args.repeats} interleaved rounds; "
             f"load {load_before[0]:.1f} -> {metrics['load_after'][0]:.1f}; traced arithmetic per state "
             f"derivative {traced} (x4 per RK4 step); the last three columns per layout: " + " / ".join(LAYOUTS), "",
             "| batch | " + " | ".join(f"{l}: robot-steps/s (× vmap)" for l in LAYOUTS)
             + " | cores busy (CPU ÷ wall) | kernels per step | compiled arithmetic per step | max rel. diff |",
             "|---:|" + "---:|" * (len(LAYOUTS) + 4)]
    for r in rows:
        cells = [f"{r[l]['steps_per_s']:.3g} ({r[l]['speedup_over_vmap']:.2f})" for l in LAYOUTS]
        lines.append(f"| {r['batch']} | " + " | ".join(cells)
                     + " | " + " / ".join(f"{r[l]['cores_busy']:.1f}" for l in LAYOUTS)
                     + " | " + " / ".join(str(r[l]["body_kernels"]) for l in LAYOUTS)
                     + " | " + " / ".join(str(r[l]["arithmetic_ops"]) for l in LAYOUTS)
                     + f" | {max(r[l]['max_rel_diff_to_vmap'] for l in LAYOUTS):.1e} |")
    report(args.out, metrics, lines)
    _figure(args.out, rows, args)
    return metrics


def _figure(out_dir: str, rows: list, args) -> None:
    from experiments.common import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for l in LAYOUTS:
        ax.plot([r["batch"] for r in rows], [r[l]["steps_per_s"] for r in rows], "o-", label=l)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("batch (rollouts)")
    ax.set_ylabel("robot-steps/s (median)")
    n = rows[0]["devices"]
    ax.set_title(f"open-loop 3UPS/PU plant, RK4, {args.dtype}, {n} CPU device{'s' if n > 1 else ''}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    save_figure(fig, os.path.join(out_dir, "layout.png"))


if __name__ == "__main__":
    main()
