"""``python -m experiments.bench_dynamics_rrc``: cost of one 3-RRC Udwadia–Kalaba evaluation.

    python -m experiments.bench_dynamics_rrc
    python -m experiments.bench_dynamics_rrc --batches 1,64,1024 --repeats 20 --no-pinv

Times ``rrc.uk_dynamics`` (M, Q, A, b, friction C, then U-K with the Cholesky
form of B⁺) jitted, at random consistent states inside the workspace:

- single call: µs per call of the jitted function on one state, dispatch
  included (what a Python loop pays), and µs per evaluation inside one
  compiled ``lax.fori_loop`` of ``--loop`` evaluations (no dispatch);
- batched: ``jax.vmap`` over 1, 64, 1024, 8192 states, evaluations/s.

Compilation is timed apart (``lower().compile()``); every timed call ends in
``block_until_ready``; numbers are medians over ``--repeats``. float32 and
float64. ``--no-pinv`` skips the comparison with the generic SVD-pinv path of
:func:`jaxrobot.constraints.udwadia_kalaba` (``full_rank=False``).
Writes ``results/bench_dynamics_rrc/metrics.json`` and ``throughput.png``.
The host's load average and XLA_FLAGS are recorded: on a shared machine other
processes' load shows in the numbers (the minimum over repeats and the process
CPU time are recorded too). By default XLA's multi-threaded Eigen pool is off
(``--xla_cpu_multi_thread_eigen=false``), and the SVD-pinv variant stops at
batch 1024 (``--pinv-max-batch``): its batch-8192 runs hung intermittently in
``block_until_ready`` on the shared 2-core host (worker threads all idle on
futexes; seen with and without the Eigen flag; the Cholesky path never hung).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.bench_dynamics_rrc", description=__doc__.split("\n")[0])
    p.add_argument("--batches", default="1,64,1024,8192", help="vmap batch sizes")
    p.add_argument("--dtypes", default="float32,float64")
    p.add_argument("--repeats", type=int, default=30, help="timed calls per point (median)")
    p.add_argument("--single-calls", type=int, default=2000, help="timed single dispatches (median)")
    p.add_argument("--loop", type=int, default=1000, help="evaluations inside one compiled fori_loop")
    p.add_argument("--no-pinv", action="store_true", help="skip the generic SVD-pinv variant")
    p.add_argument("--pinv-max-batch", type=int, default=1024,
                   help="largest vmap batch for the SVD-pinv variant (its 8192 batch hung intermittently on CPU)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--multi-thread-eigen", action="store_true",
                   help="keep XLA's multi-threaded Eigen pool (default off: it intermittently hung the batched"
                        " SVD runs on the shared 2-core host, a known XLA CPU pool wedge)")
    p.add_argument("--out", default=os.path.join("results", "bench_dynamics_rrc"))
    return p


def _states(n, seed, dtype):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxrobot.robots import rrc

    P = rrc.default_params()
    rng = np.random.default_rng(seed)
    p = jnp.asarray(rng.uniform(-0.08, 0.08, (n, 3)))
    pd = jnp.asarray(rng.normal(scale=0.2, size=(n, 3)))
    tau = jnp.asarray(rng.normal(scale=2.0, size=(n, 3)))
    ik = lambda x: rrc.inverse_kinematics(P, x)
    q, qd = jax.jit(jax.vmap(lambda x, v: jax.jvp(ik, (x,), (v,))))(p, pd)
    return tuple(a.astype(dtype) for a in (q, qd, tau))


def _evaluator(method):
    from jaxrobot.constraints import udwadia_kalaba
    from jaxrobot.robots import rrc

    P = rrc.default_params()
    if method == "cholesky":
        return lambda q, qd, tau: rrc.uk_dynamics(P, q, qd, tau)[0]

    def generic(q, qd, tau):
        M, Q = rrc.unconstrained_dynamics(P, q, qd, tau)
        A, b = rrc.constraint_matrices(P, q, qd)
        return udwadia_kalaba(M, Q, A, b, rrc.friction_force(P, q, qd), full_rank=False)[0]

    return generic


def _timed(fn, args, repeats):
    import jax
    import numpy as np

    jax.block_until_ready(fn(*args))  # warm-up
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    # wall-clock median (reported), its minimum, and the process CPU time (all threads) median:
    # on a loaded shared host the minimum and the CPU time show what the code costs undisturbed
    return float(np.median(ts)), float(np.min(ts)), float(np.median(cs))


def _compile(fn, args):
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def run(args) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    batches = [int(b) for b in args.batches.split(",")]
    methods = ["cholesky"] + ([] if args.no_pinv else ["pinv"])
    rows = []
    for dtype_name in args.dtypes.split(","):
        dtype = jnp.dtype(dtype_name)
        q, qd, tau = _states(max(batches), args.seed, dtype)
        for method in methods:
            f = _evaluator(method)
            # single call, dispatch included
            one = (q[0], qd[0], tau[0])
            compiled, t_c = _compile(f, one)
            assert compiled(*one).dtype == dtype
            t_single, t_single_min, c_single = _timed(compiled, one, args.single_calls)

            # in-graph: fori_loop of evaluations; q and q̇ are perturbed by the carry so that XLA cannot
            # hoist the q-only work (M, A, their factorizations) out of the loop
            def looped(q, qd, tau, n=args.loop):
                def body(i, acc):
                    return acc + f(q + 1e-12 * acc, qd + 1e-12 * acc, tau)

                return jax.lax.fori_loop(0, n, body, jnp.zeros_like(q))

            compiled_loop, t_cl = _compile(looped, one)
            t_loop, t_loop_min, c_loop = (t / args.loop for t in _timed(compiled_loop, one, max(3, args.repeats // 3)))
            rows.append(dict(dtype=dtype_name, method=method, kind="single", batch=1, compile_s=t_c,
                             median_s=t_single, min_s=t_single_min, cpu_median_s=c_single,
                             us_per_eval=1e6 * t_single, evals_per_s=1.0 / t_single))
            rows.append(dict(dtype=dtype_name, method=method, kind="fori_loop", batch=1, compile_s=t_cl,
                             median_s=t_loop, min_s=t_loop_min, cpu_median_s=c_loop,
                             us_per_eval=1e6 * t_loop, evals_per_s=1.0 / t_loop))
            print(f"[{dtype_name} {method}] single call {1e6 * t_single:8.2f} us (min {1e6 * t_single_min:.2f}, "
                  f"compile {t_c:.2f} s); in fori_loop {1e6 * t_loop:8.2f} us/eval (min {1e6 * t_loop_min:.2f})",
                  flush=True)
            for n in batches:
                if method == "pinv" and n > args.pinv_max_batch:
                    continue
                xs = (q[:n], qd[:n], tau[:n])
                compiled_b, t_cb = _compile(jax.vmap(f), xs)
                t_b, t_b_min, c_b = _timed(compiled_b, xs, args.repeats)
                rows.append(dict(dtype=dtype_name, method=method, kind="vmap", batch=n, compile_s=t_cb,
                                 median_s=t_b, min_s=t_b_min, cpu_median_s=c_b,
                                 us_per_eval=1e6 * t_b / n, evals_per_s=n / t_b, evals_per_s_best=n / t_b_min))
                print(f"[{dtype_name} {method}] vmap batch {n:6d}: {n / t_b:12.4g} evals/s "
                      f"(best {n / t_b_min:.4g}; {1e6 * t_b / n:8.3f} us/eval, compile {t_cb:.2f} s)", flush=True)
    dev = jax.devices()[0]
    return dict(
        benchmark="bench_dynamics_rrc",
        function="jaxrobot.robots.rrc.uk_dynamics (friction on); 'pinv' = generic udwadia_kalaba(full_rank=False)",
        jax=jax.__version__, backend=jax.default_backend(), device=str(dev.device_kind),
        host=platform.node(), cpu_count=os.cpu_count(),
        load_average=os.getloadavg() if hasattr(os, "getloadavg") else None,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        repeats=args.repeats, single_calls=args.single_calls, loop=args.loop, rows=rows,
    )


def plot(metrics: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = metrics["rows"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for dtype in sorted({r["dtype"] for r in rows}):
        for method in sorted({r["method"] for r in rows}):
            sel = sorted((r for r in rows if r["dtype"] == dtype and r["method"] == method and r["kind"] == "vmap"),
                         key=lambda r: r["batch"])
            if not sel:
                continue
            style = "-" if method == "cholesky" else "--"
            line, = ax1.loglog([r["batch"] for r in sel], [r["evals_per_s"] for r in sel], style, marker="o",
                               label=f"{dtype}, {method} (median)")
            ax1.loglog([r["batch"] for r in sel], [r["evals_per_s_best"] for r in sel], ":", color=line.get_color(),
                       alpha=0.6)
    ax1.set_xlabel("vmap batch size [states]")
    ax1.set_ylabel("throughput [evaluations/s]")
    ax1.set_title("uk_dynamics under jit(vmap); dotted: best run")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    labels, values = [], []
    for r in rows:
        if r["kind"] in ("single", "fori_loop"):
            labels.append(f"{r['dtype']}\n{r['method']}\n{'call' if r['kind'] == 'single' else 'in loop'}")
            values.append(r["us_per_eval"])
    ax2.bar(range(len(values)), values, color="tab:blue")
    ax2.set_xticks(range(len(values)))
    ax2.set_xticklabels(labels, fontsize=7)
    ax2.set_ylabel("time per evaluation [µs]")
    ax2.set_title(f"single state ({metrics['backend']}, load {metrics['load_average'][0]:.1f})"
                  if metrics.get("load_average") else f"single state ({metrics['backend']})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    args = build_parser().parse_args(argv)
    if not args.multi_thread_eigen:  # must precede the first jax import
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    os.makedirs(args.out, exist_ok=True)
    metrics = run(args)
    mpath = os.path.join(args.out, "metrics.json")
    with open(mpath, "w") as f:
        json.dump(metrics, f, indent=2)
    ppath = os.path.join(args.out, "throughput.png")
    plot(metrics, ppath)
    print(f"wrote {mpath} and {ppath}")


if __name__ == "__main__":
    main()
