"""Does a found jump hold when C MuJoCo's constraint solver converges? Knots scored at several iteration caps.

    python -m benchmarks.solver_convergence \\
        --knots benchmarks/results/laikago_cpu_native_256_0.325-0.40m_from_0.30m_knots.npz:curriculum_stage3_best_knots@0.40 \\
        --iterations 4 6 20 100 --out benchmarks/results/solver_convergence.json

Each ``--knots`` entry is ``FILE.npz:KEY@HEIGHT``: one (N, action_dim) knot
sequence and the box height, m, it is scored on. Every entry is evaluated by the
native backend (float64 C MuJoCo) with the scene's Newton solver capped at each
``--iterations`` count (``FitnessOptions.iterations``; ``--ls-iterations`` for
the line search, the scene's by default), under a preset's utility and success
test (``--preset``, default ``fast``). C MuJoCo's Newton solver stops at its
tolerance, so a cap above what a step needs changes nothing: entries whose
outcome still changes between the two highest caps have not converged. Prints a
table, writes JSON (machine, options, one row per entry and cap); asserts
nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

import mjx_curriculum as mc
from benchmarks.height_tolerance import parse_jump, preset_task
from benchmarks.throughput import machine_info, write_result
from experiments.presets import PRESETS


def _load(file: str, key: str) -> np.ndarray:
    with np.load(file) as z:
        if key not in z.files:
            raise ValueError(f"{file} holds no {key!r}")
        return np.asarray(z[key], np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump")
    p.add_argument("--knots", nargs="+", required=True, help="FILE.npz:KEY@HEIGHT entries")
    p.add_argument("--iterations", nargs="+", type=int, default=[4, 6, 20, 100], help="Newton iteration caps")
    p.add_argument("--ls-iterations", type=int, default=None, help="line-search cap (default: the scene's)")
    p.add_argument("--preset", default="fast", help="whose utility and success test score the knots")
    p.add_argument("--duration", type=float, default=None, help="override the episode length, s")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_convergence.json"))
    args = p.parse_args(argv)
    if min(args.iterations) < 1 or (args.ls_iterations is not None and args.ls_iterations < 1):
        print("error: --iterations and --ls-iterations must be >= 1", file=sys.stderr)
        return 2
    if args.preset not in PRESETS:
        print(f"error: --preset must be one of {sorted(PRESETS)}, got {args.preset!r}", file=sys.stderr)
        return 2
    try:
        task, preset_options, _ = preset_task(args.task, args.preset)
        entries = [parse_jump(s, "--knots") for s in args.knots]
        knots = [_load(file, key) for file, key, _ in entries]
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for (file, key, height), k in zip(entries, knots, strict=True):
        if k.ndim != 2 or k.shape[1] != task.action_dim:
            print(
                f"error: {file}:{key} must hold (N, {task.action_dim}) knots, got {k.shape}", file=sys.stderr
            )
            return 2
        if not 0.0 <= height <= task.max_box_height:
            print(f"error: height {height} outside [0, {task.max_box_height}] m", file=sys.stderr)
            return 2
    if args.duration is not None:
        task = dataclasses.replace(task, duration=args.duration)
    iterations = sorted(set(args.iterations))
    rows = []
    print(f"{'knots':<60} {'box m':>6} {'iter':>5} {'J':>10} {'solved':>6} {'x m':>7} {'s':>6}")
    for cap in iterations:
        options = dataclasses.replace(preset_options, iterations=cap, ls_iterations=args.ls_iterations)
        fitness = mc.make_fitness(task, knots[0].shape[0], "native", options=options)
        for (file, key, height), k in zip(entries, knots, strict=True):
            start = time.perf_counter()
            m = fitness.metrics(k[None], height)
            row = {
                "knots": f"{Path(file).name}:{key}",
                "height": height,
                "iterations": cap,
                "ls_iterations": args.ls_iterations,
                "utility": float(m.utility[0]),
                "success": bool(m.success[0]),
                "final_position": np.round(np.asarray(m.final_position[0], np.float64), 4).tolist(),
                "goal_distance": float(m.goal_distance[0]),
                "seconds": time.perf_counter() - start,
            }
            rows.append(row)
            print(
                f"{row['knots'][-60:]:<60} {height:>6.3f} {cap:>5} {row['utility']:>10.2f} "
                f"{'yes' if row['success'] else 'no':>6} {row['final_position'][0]:>7.3f} {row['seconds']:>6.1f}",
                flush=True,
            )
    top, below = iterations[-1], iterations[-2] if len(iterations) > 1 else None
    unconverged = []
    if below is not None:
        by = {(r["knots"], r["height"], r["iterations"]): r for r in rows}
        for r in rows:
            if r["iterations"] == top and by[(r["knots"], r["height"], below)]["utility"] != r["utility"]:
                unconverged.append(f"{r['knots']}@{r['height']}")
    result = {
        "machine": machine_info(),
        "options": {
            "task": task.name,
            "preset": args.preset,
            "iterations": iterations,
            "ls_iterations": args.ls_iterations,
            "duration": args.duration,
        },
        # Entries whose utility still differs between the two highest caps.
        "unconverged": unconverged,
        "rows": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
