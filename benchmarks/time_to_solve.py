"""Wall-clock time to solve a curriculum, compilation included, for a few settings.

    python -m benchmarks.time_to_solve --task laikago_jump --settings 1024x30 2048x20 \\
        --out benchmarks/results/time_to_solve.json [--baseline] [--seeds 0 1 2]

A setting is ``POPULATIONxGENERATIONS`` (generations per stage). For each
setting and seed the curriculum runs to the target height (or its first failed
stage); ``--baseline`` also runs direct CMA-ES on the target with the same
budget. Rows hold solved, failed stage, wall and compile time. The fastest
setting that solves is the candidate for the ``fast`` preset.
Checkpoints go under ``--checkpoints`` so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax

import mjx_curriculum as mc


def parse_setting(text: str) -> tuple[int, int]:
    try:
        pop, gens = text.lower().split("x")
        return int(pop), int(gens)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"setting must look like 1024x30, got {text!r}") from e


def printer(every: int):
    def report(p: mc.Progress) -> None:
        if p.generation % every == 0 or p.generation == p.generations:
            print(
                f"  [{p.run} stage {p.stage} gen {p.generation}/{p.generations}] "
                f"best {p.best_utility:.3f} mean {p.mean_utility:.3f} best-so-far {p.best_so_far:.3f}",
                flush=True,
            )

    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="laikago_jump")
    parser.add_argument("--settings", nargs="+", type=parse_setting, default=[(1024, 30)])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--sigma", type=float, default=0.3)
    parser.add_argument("--sigma-max", type=float, default=None, help="cap on the step size (CMA_ES)")
    parser.add_argument("--backend", default="auto")
    parser.add_argument("--baseline", action="store_true", help="also run direct search with the same budget")
    parser.add_argument("--continue-on-failure", action="store_true")
    parser.add_argument("--heights", nargs="+", type=float, default=None, help="override the curriculum, m")
    parser.add_argument(
        "--duration", type=float, default=None, help="override the episode length, s (tiny CI runs)"
    )
    parser.add_argument(
        "--stop-when-solved", action="store_true", help="end each stage once its best member succeeds"
    )
    parser.add_argument("--checkpoint-every", type=int, default=None, help="chunk length, generations")
    parser.add_argument("--orientation-weight", type=float, default=1.0, help="utility weight (default 1)")
    parser.add_argument("--print-every", type=int, default=10)
    parser.add_argument("--checkpoints", type=Path, default=None, help="checkpoint root (resumable)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/time_to_solve.json"))
    args = parser.parse_args(argv)
    try:
        task = mc.tasks.get(args.task)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.duration is not None:
        task = dataclasses.replace(task, duration=args.duration)
    rows = []
    if args.out.exists():
        rows = json.loads(args.out.read_text()).get("rows", [])
    done = {(r["run"], r["population"], r["generations"], r["seed"]) for r in rows}
    machine = {"device_kind": jax.devices()[0].device_kind, "jax": jax.__version__}
    for pop, gens in args.settings:
        for seed in args.seeds:
            config = mc.CurriculumConfig(
                heights=tuple(args.heights) if args.heights else None,
                generations=gens,
                population=pop,
                sigma=args.sigma,
                sigma_max=args.sigma_max,
                seed=seed,
                backend=args.backend,
                continue_on_failure=args.continue_on_failure,
                stop_when_solved=args.stop_when_solved,
                checkpoint_every=args.checkpoint_every,
                fitness_options=mc.FitnessOptions(orientation_weight=args.orientation_weight),
            )
            runs = [("curriculum", mc.run_curriculum)] + (
                [("baseline", mc.run_baseline)] if args.baseline else []
            )
            for name, fn in runs:
                if (name, pop, gens, seed) in done:
                    continue
                ckpt = None
                if args.checkpoints is not None:
                    ckpt = args.checkpoints / f"{task.name}-{name}-{pop}x{gens}-s{seed}"
                print(f"{name}: population {pop}, {gens} generations per stage, seed {seed}", flush=True)
                t0 = time.perf_counter()
                result = fn(task, config, checkpoint_dir=ckpt, progress=printer(args.print_every))
                elapsed = time.perf_counter() - t0
                summary = result.summary()
                last = result.stages[-1]
                row = {
                    "run": name,
                    "task": task.name,
                    "population": pop,
                    "generations": gens,
                    "generations_run": [s.generations for s in result.stages],
                    "seed": seed,
                    "solved": result.solved,
                    "failed_stage": result.failed_stage,
                    "completed_stages": len(result.stages),
                    "planned_stages": result.planned_stages,
                    "wall_time_s": result.wall_time,
                    "this_process_s": elapsed,
                    "compile_time_s": result.compile_time,
                    "env_steps": result.env_steps,
                    "final_goal_distance": last.goal_distance,
                    "final_max_height": last.max_height,
                    "final_utility": last.best_utility,
                    "backend": result.backend,
                    "device_kind": jax.devices()[0].device_kind,
                    "stages": summary["stages"],
                    "best_knots": last.best_knots.tolist(),
                }
                rows.append(row)
                print(
                    f"  -> solved={row['solved']} failed_stage={row['failed_stage']} "
                    f"wall={row['wall_time_s']:.1f}s compile={row['compile_time_s']:.1f}s "
                    f"goal_distance={row['final_goal_distance']:.3f}",
                    flush=True,
                )
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps({"machine": machine, "rows": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
