"""What gradient refinement does to a found trajectory, for several gradient windows.

    python -m benchmarks.refine_study --task laikago_jump \\
        --knots runs/x/best_knots.npz:curriculum_stage0_best_knots --height 0.20 \\
        --fitness '{"orientation_weight": 2, "joint_weight": 0.25, "final_weight": 10}' \\
        --windows full 200 50 10 --steps 20 --out benchmarks/results/refine_laikago.json

For each gradient window (``full``: the whole episode; a number: the gradient
is cut every that many control steps) it runs ``mjx_curriculum.refine`` from
the given knots, scored by ``--scoring`` (the C rollout by default, as the
curriculum scores on a CPU) and records: the utility, smoothness and success
before and after, whether the refined knots would be kept, every step's
gradient norm (before clipping) and score, and the time. Writes JSON; asserts
nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import mjx_curriculum as mc
from benchmarks.replay import _load
from benchmarks.throughput import write_result
from mjx_curriculum import report


def _range(norms: np.ndarray) -> str:
    finite = norms[np.isfinite(norms)]
    return f"{finite.min():.3g}..{finite.max():.3g}" if finite.size else "non-finite"


def _window(text: str) -> int | None:
    return None if text == "full" else int(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump")
    p.add_argument("--knots", required=True, help="FILE.npz:KEY holding (N, action_dim) knots")
    p.add_argument("--height", type=float, required=True, help="box height, m")
    p.add_argument("--fitness", default="{}", help="FitnessOptions fields as JSON (the run's utility)")
    p.add_argument("--windows", nargs="+", default=["full", "200", "50", "10"], help="full or control steps")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--lr", type=float, default=0.01)
    p.add_argument("--smoothness", type=float, default=0.0)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--mode", default="reverse", choices=["reverse", "forward"])
    p.add_argument("--scoring", default="native", choices=["native", "mjx"])
    p.add_argument("--duration", type=float, default=None, help="override the episode length, s")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/refine_study.json"))
    args = p.parse_args(argv)
    try:
        task = mc.tasks.get(args.task)
        if args.duration is not None:
            import dataclasses

            task = dataclasses.replace(task, duration=args.duration)
        options = mc.FitnessOptions(**json.loads(args.fitness))
        knots = _load(args.knots)
        windows = [_window(w) for w in args.windows]
        configs = [
            mc.RefineConfig(
                steps=args.steps,
                learning_rate=args.lr,
                smoothness_weight=args.smoothness,
                max_grad_norm=args.clip,
                gradient_window=w,
                mode=args.mode,
            )
            for w in windows
        ]
    except (ValueError, KeyError, OSError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    env = mc.EnvParams.of(args.height)
    scoring = mc.make_fitness(task, knots.shape[0], args.scoring, options=options)
    evaluate = jax.jit(scoring.metrics)
    before = evaluate(knots[None], env)
    rows = []
    for w, config in zip(args.windows, configs, strict=True):
        refiner = jax.jit(mc.make_refiner(task, knots.shape[0], config, options, scoring=scoring))
        t0 = time.perf_counter()
        compiled = refiner.lower(knots, env).compile()
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        trace = jax.block_until_ready(compiled(knots, env))
        run_s = time.perf_counter() - t0
        after = evaluate(np.asarray(trace.knots)[None], env)
        kept = bool(trace.improved) and (bool(after.success[0]) or not bool(before.success[0]))
        norms = np.asarray(trace.grad_norms, np.float64)
        row = {
            "window": w,
            "utility_before": float(trace.initial_utility),
            "utility_after": float(trace.utility),
            "smoothness_before": float(trace.initial_smoothness),
            "smoothness_after": float(trace.smoothness),
            "success_before": bool(before.success[0]),
            "success_after": bool(after.success[0]),
            "goal_distance_after": float(after.goal_distance[0]),
            "improved": bool(trace.improved),
            "kept": kept,
            "finite": bool(trace.finite),
            "grad_norms": norms.tolist(),
            "scores": np.asarray(trace.scores, np.float64).tolist(),
            "surrogate": np.asarray(trace.surrogate, np.float64).tolist(),
            "compile_s": compile_s,
            "run_s": run_s,
        }
        rows.append(row)
        print(
            f"window {w:>5}: J {row['utility_before']:.3f} -> {row['utility_after']:.3f}, smoothness "
            f"{row['smoothness_before']:.3g} -> {row['smoothness_after']:.3g}, grad norm "
            f"{_range(norms)}, kept {kept}, success "
            f"{row['success_before']} -> {row['success_after']}, {run_s:.0f} s (+{compile_s:.0f} s compile)",
            flush=True,
        )
    result = {
        "machine": {
            "device_kind": jax.devices()[0].device_kind,
            "jax": jax.__version__,
            "mujoco": __import__("mujoco").__version__,
        },
        "task": task.name,
        "duration_s": task.duration,
        "height": args.height,
        "knots": args.knots,
        "fitness_options": json.loads(args.fitness),
        "scoring": args.scoring,
        "steps": args.steps,
        "learning_rate": args.lr,
        "smoothness_weight": args.smoothness,
        "clip": args.clip,
        "mode": args.mode,
        "rows": rows,
    }
    write_result(args.out, report.json_safe(result), indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
