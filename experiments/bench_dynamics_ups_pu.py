"""Benchmark: 3UPS/PU forward dynamics, jitted and vmapped, float32 and float64.

For each precision (each in its own subprocess, so ``jax_enable_x64`` is set
before any array exists) and each batch size: the first call (trace + compile +
run) is timed apart, then the median (and min) of ``--repeats`` calls with
``block_until_ready``. Parameters are passed as a traced argument (as the
simulator does), not folded in as constants. Also records the compiled HLO's
fusion and op counts at the largest batch, which is what decides the speed on
CPU.

    python -m experiments.bench_dynamics_ups_pu [--batches 1 64 1024 8192] [--repeats 30]

Writes results/bench_dynamics_ups_pu/metrics.json and evals_per_second.png.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import re
import subprocess
import sys
import time

TARGET_F32_8192 = 5e6  # evaluations / s (issue target, float32, batch 8192, 2 cores)


def _worker(precision: str, batches: list[int], repeats: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", precision == "float64")
    import jax.numpy as jnp
    import numpy as np

    from jaxrobot.robots import ups_pu

    dtype = jnp.float64 if precision == "float64" else jnp.float32
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), ups_pu.default_params())
    rng = np.random.default_rng(0)
    n = max(batches)
    lo = np.array([ups_pu.Z_LIMITS[0], -ups_pu.ANGLE_LIMIT, -ups_pu.ANGLE_LIMIT])
    hi = np.array([ups_pu.Z_LIMITS[1], ups_pu.ANGLE_LIMIT, ups_pu.ANGLE_LIMIT])
    X = jnp.asarray(rng.uniform(lo, hi, size=(n, 3)), dtype)
    XD = jnp.asarray(rng.normal(size=(n, 3)) * [0.3, 1.0, 1.0], dtype)
    TAU = jnp.asarray(20.0 + 5.0 * rng.normal(size=(n, 3)), dtype)

    def timed(f, *args):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        first = time.perf_counter() - t0
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            ts.append(time.perf_counter() - t0)
        return first, float(np.median(ts)), float(np.min(ts))

    out = {"precision": precision, "jax": jax.__version__, "device": str(jax.devices()[0]),
           "cpu_count": os.cpu_count(), "repeats": repeats}
    single = jax.jit(ups_pu.forward_dynamics)
    first, med, mn = timed(single, params, X[0], XD[0], TAU[0])
    out["single"] = {"first_call_s": first, "median_us": med * 1e6, "min_us": mn * 1e6}
    print(f"  [{precision}] jit(forward_dynamics), one sample: first call {first:.2f} s, "
          f"median {med * 1e6:.1f} µs", flush=True)
    batched = jax.jit(jax.vmap(ups_pu.forward_dynamics, in_axes=(None, 0, 0, 0)))
    out["vmap"] = {}
    for b in batches:
        args = (params, X[:b], XD[:b], TAU[:b])
        first, med, mn = timed(batched, *args)
        out["vmap"][str(b)] = {"first_call_s": first, "median_s": med, "min_s": mn,
                               "evals_per_s": b / med, "evals_per_s_best": b / mn}
        print(f"  [{precision}] vmap batch {b:5d}: first call {first:.2f} s, median {med * 1e3:.3f} ms "
              f"-> {b / med:.3g} evals/s (best {b / mn:.3g})", flush=True)
    # what the compiled program looks like at the largest batch
    b = max(batches)
    compiled = batched.lower(params, X[:b], XD[:b], TAU[:b]).compile()  # cached: no new compile
    hlo = compiled.as_text()
    entry = hlo[hlo.index("ENTRY"):]
    ops = collections.Counter(re.findall(r"= \S+ ([a-z][\w-]*)\(", hlo))
    out["hlo"] = {"batch": b, "fusions": entry.count(" fusion("),
                  "ops_in_all_computations": dict(ops.most_common(12))}
    return out


def _plot(metrics: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for prec, res in metrics["runs"].items():
        bs = sorted(int(b) for b in res["vmap"])
        ax.plot(bs, [res["vmap"][str(b)]["evals_per_s"] for b in bs], "o-", label=f"{prec} (median)")
    ax.axhline(TARGET_F32_8192, color="gray", ls="--", lw=1, label="target 5e6/s (float32, 8192)")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("vmap batch size [samples]")
    ax.set_ylabel("forward_dynamics evaluations per second [1/s]")
    ax.set_title(f"3UPS/PU forward dynamics, jit+vmap on {metrics['device']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 8192])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--precisions", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    ap.add_argument("--out", default="results/bench_dynamics_ups_pu")
    ap.add_argument("--worker", choices=["float32", "float64"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print("JSON:" + json.dumps(_worker(args.worker, args.batches, args.repeats)))
        return

    os.makedirs(args.out, exist_ok=True)
    runs = {}
    for prec in args.precisions:
        print(f"[{prec}] starting a fresh process (x64 must be set before any array exists)", flush=True)
        cmd = [sys.executable, "-m", "experiments.bench_dynamics_ups_pu", "--worker", prec,
               "--repeats", str(args.repeats), "--batches", *map(str, args.batches)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        for line in proc.stdout.splitlines():
            if line.startswith("JSON:"):
                runs[prec] = json.loads(line[5:])
            else:
                print(line, flush=True)
        if proc.returncode != 0 or prec not in runs:
            sys.stderr.write(proc.stderr)
            raise SystemExit(f"{prec} benchmark failed (exit {proc.returncode})")

    first = next(iter(runs.values()))
    metrics = {"what": "jit(vmap(ups_pu.forward_dynamics)), params traced, inputs random in the workspace",
               "device": first["device"], "cpu_count": first["cpu_count"], "jax": first["jax"],
               "load_average_1min": os.getloadavg()[0], "runs": runs}
    if "float32" in runs and "8192" in runs["float32"]["vmap"]:
        rate = runs["float32"]["vmap"]["8192"]["evals_per_s"]
        metrics["target_float32_8192"] = {"target": TARGET_F32_8192, "median_evals_per_s": rate,
                                          "met": rate >= TARGET_F32_8192}
        print(f"float32 batch 8192: {rate:.3g} evals/s (median) vs target {TARGET_F32_8192:.0e}: "
              f"{'met' if rate >= TARGET_F32_8192 else 'NOT met'}")
    path_json = os.path.join(args.out, "metrics.json")
    with open(path_json, "w") as f:
        json.dump(metrics, f, indent=2)
    path_png = os.path.join(args.out, "evals_per_second.png")
    _plot(metrics, path_png)
    print(f"wrote {path_json} and {path_png}")


if __name__ == "__main__":
    main()
