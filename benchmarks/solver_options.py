"""Constraint-solver options: speed of the MJX fitness and its error against a converged C reference.

    python -m benchmarks.solver_options --population 64 --duration 0.4 --out benchmarks/results/solver_cpu.json

For each (iterations, ls_iterations): MJX env-steps/s (median of 3 after warm-up) and the largest qpos
error over the episode against C MuJoCo with iterations=100, ls_iterations=50 (float64), on calm
random knots (scale 0.15 rad). Writes JSON; asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

import mjx_curriculum as mc
from mjx_curriculum import _native


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump")
    p.add_argument("--population", type=int, default=64)
    p.add_argument("--duration", type=float, default=0.4)
    p.add_argument(
        "--settings", nargs="+", default=["1x4", "2x4", "4x8", "8x8"], help="ITERATIONSxLS_ITERATIONS"
    )
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_options.json"))
    args = p.parse_args(argv)
    task = dataclasses.replace(mc.tasks.get(args.task), duration=args.duration)
    knots = 0.15 * jax.random.normal(jax.random.PRNGKey(0), (args.population, 20, 6))
    rows = []
    for setting in args.settings:
        it, ls = (int(v) for v in setting.split("x"))
        fitness = mc.make_fitness(task, 20, "mjx", iterations=it, ls_iterations=ls)
        f = jax.jit(lambda k, fitness=fitness: fitness.metrics(k, 0.2, trajectory=True))
        t0 = time.perf_counter()
        m = jax.block_until_ready(f(knots))
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(knots))
            times.append(time.perf_counter() - t0)
        ctrl = np.asarray(task.action_to_ctrl(mc.decode(fitness.basis, knots[:4])))
        err = max(
            float(
                np.max(
                    np.abs(
                        np.asarray(m.trajectory[i])
                        - _native.mj_step_qpos(task, ctrl[i], iterations=100, ls_iterations=50)
                    )
                )
            )
            for i in range(4)
        )
        steps = args.population * task.num_steps
        row = {
            "iterations": it,
            "ls_iterations": ls,
            "steps_per_s": steps / statistics.median(times),
            "first_call_s": compile_s,
            "max_qpos_error": err,
            "device_kind": jax.devices()[0].device_kind,
        }
        rows.append(row)
        print(
            f"iterations {it} ls {ls}: {row['steps_per_s']:.4g} env-steps/s, max qpos error {err:.2e}",
            flush=True,
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"task": task.name, "duration": args.duration, "population": args.population, "rows": rows},
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
