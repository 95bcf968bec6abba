"""Wall-clock time to solve a curriculum, compilation included, and success rate over seeds.

    python -m benchmarks.time_to_solve --task half_cheetah_jump --settings 16x150 64x150 \\
        --seeds 0 1 2 --baseline --out benchmarks/results/tts.json --plot tts.png

A setting is ``POPULATIONxGENERATIONS`` (generations per stage). Every other
option comes from an experiment preset (``--preset``, default ``fast``, as
``python -m experiments.<task>`` resolves it for the backend; ``--flags`` adds
that command's flags, e.g. ``--flags "--sigma 0.3 --retime 0"``). For each
setting and seed the curriculum runs to the target height (or its first failed
stage); ``--baseline`` also runs direct CMA-ES on the target with the same
budget and population. Rows hold solved, failed stage, wall and compile time;
the table at the end, and ``--plot``, give the success rate against the
population. Rows already in ``--out`` are kept and not run again (as are keys
such as a ``note`` added to it; ``machine`` is this run's), and
checkpoints go under ``--checkpoints``, so an interrupted run resumes (Ctrl-C
stops at the next checkpoint; the same command goes on). MuJoCo's own warnings
(members whose simulation diverged) go to ``--out`` with the suffix
``.mujoco.log``, not to the terminal.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

import jax
import mujoco

import mjx_curriculum as mc
from experiments import _cli, _terminal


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


def resolve(task_name: str, preset: str, pop: int, gens: int, seed: int, backend: str, flags: list[str]):
    """The task and config that ``python -m experiments.<task>`` would run for these settings."""
    argv = ["--preset", preset, "--population", str(pop), "--generations", str(gens)]
    argv += ["--seed", str(seed), "--backend", backend, *flags]
    args = _cli.build_parser(task_name, "").parse_args(argv)
    task = _cli.resolve_task(args, mc.tasks.get(task_name))
    return task, _cli.resolve_config(args, task, mc)


def success_table(rows: list[dict]) -> list[dict]:
    """Per run and population: seeds run, solved, success rate, median wall time of the solved."""
    table = []
    for run in ("curriculum", "baseline"):
        for pop in sorted({r["population"] for r in rows if r["run"] == run}):
            these = [r for r in rows if r["run"] == run and r["population"] == pop]
            solved = [r for r in these if r["solved"]]
            times = [r["wall_time_s"] for r in solved]
            table.append(
                {
                    "run": run,
                    "population": pop,
                    "seeds": len(these),
                    "solved": len(solved),
                    "success_rate": len(solved) / len(these),
                    "median_solved_wall_s": statistics.median(times) if times else None,
                }
            )
    return table


def print_success_table(table: list[dict]) -> None:
    """``success_table``'s rows as a table on stdout."""
    print(f"{'run':<11} {'population':>10} {'seeds':>5} {'solved':>6} {'rate':>5} {'median s':>9}")
    for t in table:
        med = "-" if t["median_solved_wall_s"] is None else f"{t['median_solved_wall_s']:.0f}"
        print(
            f"{t['run']:<11} {t['population']:>10} {t['seeds']:>5} {t['solved']:>6} {t['success_rate']:>5.2f} {med:>9}"
        )


def plot_success(path: Path, table: list[dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for run, style in (("curriculum", "-o"), ("baseline", "--s")):
        pts = [(t["population"], t["success_rate"], t["seeds"]) for t in table if t["run"] == run]
        if pts:
            x, y, n = zip(*pts, strict=True)
            ax.plot(
                x,
                y,
                style,
                label=f"{run} ({min(n)}-{max(n)} seeds)" if min(n) != max(n) else f"{run} ({n[0]} seeds)",
            )
    ax.set_xscale("log", base=2)
    pops = sorted({t["population"] for t in table})
    ax.set_xticks(pops, [str(p) for p in pops])
    ax.minorticks_off()
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("population")
    ax.set_ylabel("success rate (target stage solved)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="laikago_jump")
    parser.add_argument("--settings", nargs="+", type=parse_setting, default=[(1024, 30)])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--preset", default="fast", help="experiment preset for every other option")
    parser.add_argument("--flags", default="", help="more experiment flags, one string (see --preset)")
    parser.add_argument("--backend", default="auto")
    parser.add_argument("--baseline", action="store_true", help="also run direct search with the same budget")
    parser.add_argument("--print-every", type=int, default=10)
    parser.add_argument("--checkpoints", type=Path, default=None, help="checkpoint root (resumable)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/time_to_solve.json"))
    parser.add_argument("--plot", type=Path, default=None, help="success rate against population, PNG")
    args = parser.parse_args(argv)
    if args.task not in mc.tasks.names():
        print(
            f"error: unknown task {args.task!r}; valid tasks: {', '.join(mc.tasks.names())}", file=sys.stderr
        )
        return 2
    flags = shlex.split(args.flags)
    try:  # the experiment's own checks: one line and exit 2 on a bad flag or value
        resolve(args.task, args.preset, *args.settings[0], args.seeds[0], args.backend, flags)
    except SystemExit as e:
        return int(e.code or 2)
    # What a person added to the file (a "note" on how its rows ran) outlives the rewrite.
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    rows = previous.get("rows", [])
    done = {(r["run"], r["population"], r["generations"], r["seed"]) for r in rows}
    machine = {
        "device_kind": jax.devices()[0].device_kind,
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
    }
    options = {"preset": args.preset, "flags": flags, "backend": args.backend}
    kept = (
        f"checkpoints in {args.checkpoints}"
        if args.checkpoints
        else "no --checkpoints: the run in flight is lost"
    )
    farewell = f"Rows so far in {args.out}, {kept}; the same command resumes."
    stopper, restore = _terminal.install_stopper(mc.request_stop, farewell)
    # Diverging members make C MuJoCo warn from every rollout thread: to a file beside --out.
    args.out.parent.mkdir(parents=True, exist_ok=True)
    mujoco_log = args.out.with_suffix(".mujoco.log")
    with _terminal.mujoco_log_to(mujoco_log):
        try:
            for pop, gens in args.settings:
                for seed in args.seeds:
                    task, config = resolve(args.task, args.preset, pop, gens, seed, args.backend, flags)
                    runs = [("curriculum", mc.run_curriculum)] + (
                        [("baseline", mc.run_baseline)] if args.baseline else []
                    )
                    for name, fn in runs:
                        if (name, pop, gens, seed) in done:
                            continue
                        if stopper.count:  # asked as the last run ended: start no other
                            raise KeyboardInterrupt
                        ckpt = None
                        if args.checkpoints is not None:
                            ckpt = args.checkpoints / f"{task.name}-{name}-{pop}x{gens}-s{seed}"
                        print(
                            f"{name}: population {pop}, {gens} generations per stage, seed {seed}", flush=True
                        )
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
                            "config": config.to_dict(),
                            "max_body_contact": None
                            if task.max_body_contact == float("inf")
                            else task.max_body_contact,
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
                        doc = {
                            **previous,
                            "machine": machine,
                            "options": options,
                            "rows": rows,
                            "success": success_table(rows),
                        }
                        args.out.write_text(json.dumps(doc, indent=1))
        except KeyboardInterrupt:
            print(
                f"\ninterrupted; rows so far in {args.out}, {kept}; the same command resumes", file=sys.stderr
            )
            _terminal.report_mujoco_log(mujoco_log)
            return 130
        finally:
            restore()
    table = success_table(rows)
    print_success_table(table)
    if args.plot is not None and table:
        plot_success(
            args.plot, table, f"{args.task}: {args.preset} preset, seeds {', '.join(map(str, args.seeds))}"
        )
        print(f"wrote {args.plot}")
    print(f"wrote {args.out}")
    _terminal.report_mujoco_log(mujoco_log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
