"""Population throughput of the fitness call: env-steps/s per backend and population.

    python -m benchmarks.throughput                         # defaults for this machine
    python -m benchmarks.throughput --tasks laikago_jump --populations 64 256 1024 \\
        --backends mjx mjx-warp native --out benchmarks/results/throughput_h100.json

Backends: ``mjx`` (MJX's JAX implementation), ``mjx-warp`` (the MJX backend with
``mjx_impl="warp"``: MuJoCo Warp's kernels; needs warp-lang) and ``native``.

For every (task, backend, population): compile time apart from the run (AOT
``lower().compile()``), one warm-up call, then the median of ``--repeats``
timed calls with ``block_until_ready``. Writes JSON (machine, versions, options,
one row per measurement, ``complete``) and a log-log plot of steps/s against
population. The JSON is rewritten after every row, ``complete`` false until the
last: a run stopped part-way keeps the rows it measured.
Benchmarks assert nothing; CI runs a tiny setting so this keeps working.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import mjx_curriculum as mc
from mjx_curriculum import _native, _warp, sharding


def _cpu_model() -> str | None:
    # The native rows depend on the host's cores, which differ between hosts of one card type.
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def machine_info() -> dict:
    dev = jax.devices()[0]
    import mujoco

    return {
        "device_kind": dev.device_kind,
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "native_threads": _native.num_threads(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
    }


def write_result(out: Path, result: dict, indent: int = 1) -> None:
    """Write a study's JSON ``result`` to ``out`` (its folder made) and say where."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=indent))
    print(f"wrote {out}")


def _save(out: Path, result: dict) -> None:
    # Through a temporary file, so that a stop mid-write leaves the last whole file.
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out)


def peak_memory() -> int | None:
    """The process's device-memory high-water mark so far (it never goes down), bytes."""
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:
        return None
    return None if not stats else int(stats.get("peak_bytes_in_use", 0))


def executable_bytes(compiled) -> int | None:
    """What one fitness call needs: its arguments, outputs and scratch buffers, bytes (XLA's count)."""
    try:
        m = compiled.memory_analysis()
    except Exception:
        return None
    if m is None:
        return None
    return int(
        m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes - m.alias_size_in_bytes
    )


def measure(
    task,
    backend: str,
    population: int,
    repeats: int,
    num_points: int,
    height: float,
    devices: int | None = None,
    warp_chunk: int | None = None,
    native_iterations: int | None = None,
    around: np.ndarray | None = None,
) -> dict:
    mesh = None
    if backend == "mjx" and devices is not None:
        mesh = sharding.population_mesh(jax.devices()[:devices])
    label, impl = backend, "jax"
    if backend == "mjx-warp":
        backend, impl = "mjx", "warp"
    opts = {} if warp_chunk is None else {"warp_chunk": warp_chunk}
    if native_iterations is not None:
        opts["native_iterations"] = native_iterations
    fitness = mc.make_fitness(task, num_points, backend, mesh=mesh, mjx_impl=impl, **opts)
    key = jax.random.PRNGKey(population)
    if around is None:
        knots = 0.2 * jax.random.normal(key, (population, *fitness.knot_shape))
    else:  # a search's population around a found jump: contact-rich, as a stage's generations are
        knots = jnp.asarray(around, jnp.float32) + 0.1 * jax.random.normal(
            key, (population, *fitness.knot_shape)
        )
    env = jnp.float32(height)
    t0 = time.perf_counter()
    compiled = jax.jit(fitness).lower(knots, env).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(knots, env))  # warm-up
    times = []
    for i in range(repeats):
        k = knots + 0.01 * i
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(k, env))
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    steps = population * task.num_steps * task.n_substeps
    return {
        "task": task.name,
        "backend": label,
        "population": population,
        "num_steps": task.num_steps * task.n_substeps,
        "steps_per_s": steps / seconds,
        "seconds_per_generation": seconds,
        "all_seconds": times,
        "compile_s": compile_s,
        # Device memory, MJX only: this call's own footprint, and the process's high-water mark
        # (which also holds every larger population measured before it).
        # (Warp's own buffers are allocated outside XLA: only the high-water mark holds them.)
        "peak_bytes": executable_bytes(compiled) if fitness.backend == "mjx" else None,
        "process_peak_bytes": peak_memory() if fitness.backend == "mjx" else None,
        "device_kind": jax.devices()[0].device_kind
        if fitness.backend == "mjx"
        else f"cpu x{_native.num_threads()}",
        "devices": (devices or 1) if fitness.backend == "mjx" else 0,
        "mjx_impl": impl if fitness.backend == "mjx" else None,
        # Control steps per call into Warp (FitnessOptions.warp_chunk, as the episode divides it).
        "warp_chunk": fitness.warp_chunk if label == "mjx-warp" else None,
        # C MuJoCo's Newton cap (FitnessOptions.native_iterations), native rows only.
        "native_iterations": fitness.task.mj_model.opt.iterations if fitness.backend == "native" else None,
    }


def add_scaling(rows: list[dict]) -> None:
    """``scaling_efficiency`` = steps/s on n devices / (n x steps/s on one), same task and population."""
    single = {
        (r["task"], r["population"]): r["steps_per_s"]
        for r in rows
        if r["backend"] == "mjx" and r["devices"] == 1
    }
    for r in rows:
        base = single.get((r["task"], r["population"]))
        if r["backend"] == "mjx" and base:
            r["scaling_efficiency"] = r["steps_per_s"] / (r["devices"] * base)
            if r["devices"] > 1:
                print(
                    f"  {r['task']} population {r['population']}: {r['devices']} devices, "
                    f"scaling efficiency {r['scaling_efficiency']:.2f}"
                )


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))

    def key(r):
        return r["task"], r["backend"], r.get("warp_chunk") or 0, r.get("native_iterations") or 0

    for k in sorted({key(r) for r in rows}):
        sel = sorted((r for r in rows if key(r) == k), key=lambda r: r["population"])
        ax.loglog(
            [r["population"] for r in sel],
            [r["steps_per_s"] for r in sel],
            "o-",
            label=f"{k[0]} / {k[1]}"
            + (f" ({k[2]} step{'s' if k[2] > 1 else ''} a call)" if k[2] else "")
            + (f" ({k[3]} solver iterations)" if k[3] else ""),
        )
    ax.set_xlabel("population")
    ax.set_ylabel("env-steps / s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"fitness throughput ({rows[0]['device_kind'] if rows else ''})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    on_accel = jax.default_backend() != "cpu"
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--tasks", nargs="+", default=["laikago_jump", "half_cheetah_jump"], help="task names"
    )
    parser.add_argument(
        "--populations",
        nargs="+",
        type=int,
        default=[64, 256, 1024, 4096, 16384] if on_accel else [16, 64, 128, 512],
        help="population sizes (default 64..16384 on a GPU, 16..512 on a CPU)",
    )
    parser.add_argument(
        "--native-populations",
        nargs="+",
        type=int,
        default=None,
        help="populations for the native backend (default: the same list, capped at 4096)",
    )
    parser.add_argument(
        "--backends",
        nargs="+",
        default=["mjx", "native"],
        choices=["mjx", "mjx-warp", "native"],
        help="mjx: MJX's JAX implementation; mjx-warp: MuJoCo Warp (needs warp-lang); native: C MuJoCo",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per point (median reported)")
    parser.add_argument("--num-points", type=int, default=20)
    parser.add_argument("--height", type=float, default=0.4, help="box height during the benchmark, m")
    parser.add_argument(
        "--duration", type=float, default=None, help="override the episode length, s (tiny CI runs)"
    )
    parser.add_argument(
        "--devices",
        nargs="+",
        type=int,
        default=None,
        help="MJX device counts to shard the population over (e.g. 1 2 4); default: one device",
    )
    parser.add_argument(
        "--warp-chunks",
        nargs="+",
        type=int,
        default=[mc.FitnessOptions().warp_chunk],
        help="mjx-warp: control steps per call into Warp, one row each (FitnessOptions.warp_chunk; "
        "1 is one call per step, as mjx.step makes)",
    )
    parser.add_argument(
        "--native-iterations",
        nargs="+",
        type=int,
        default=[mc.NATIVE_ITERATIONS],
        help="native: C MuJoCo's Newton iteration caps, one row each (FitnessOptions.native_iterations; "
        f"default {mc.NATIVE_ITERATIONS}; the scenes' own is 4)",
    )
    parser.add_argument(
        "--around",
        metavar="FILE.npz:KEY",
        help="population = these knots (N, action_dim) plus 0.1 rad noise, as a search near a found jump "
        "(contact-rich on the box); default: 0.2 rad noise around zero",
    )
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/throughput.json"))
    args = parser.parse_args(argv)
    if args.repeats < 1 or any(p < 1 for p in args.populations) or any(k < 1 for k in args.warp_chunks):
        print("error: --repeats, populations and --warp-chunks must be >= 1", file=sys.stderr)
        return 2
    if any(n < 1 for n in args.native_iterations):
        print("error: --native-iterations must be >= 1", file=sys.stderr)
        return 2
    around = None
    if args.around is not None:
        file, _, key = args.around.rpartition(":")
        try:
            with np.load(file) as z:
                around = np.asarray(z[key], np.float32)
        except (OSError, KeyError, ValueError) as e:
            print(f"error: --around {args.around}: {e}", file=sys.stderr)
            return 2
    try:
        tasks = [mc.tasks.get(name) for name in args.tasks]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.duration is not None:
        tasks = [dataclasses.replace(t, duration=args.duration) for t in tasks]
    if args.devices and max(args.devices) > jax.device_count():
        print(
            f"error: --devices asks for {max(args.devices)} devices, {jax.device_count()} present",
            file=sys.stderr,
        )
        return 2
    if "mjx-warp" in args.backends and not _warp.available():
        print(
            "error: --backends mjx-warp needs the warp-lang package (pip install 'mjx_curriculum[warp]')",
            file=sys.stderr,
        )
        return 2
    if around is not None and (
        around.ndim != 2
        or around.shape[0] != args.num_points
        or any(around.shape[1] != t.action_dim for t in tasks)
    ):
        print(
            f"error: --around knots must be (N={args.num_points}, each task's action_dim), got {around.shape}",
            file=sys.stderr,
        )
        return 2
    rows = []
    result = {
        "machine": machine_info(),
        "options": {
            "num_points": args.num_points,
            "height": args.height,
            "repeats": args.repeats,
            "duration": args.duration,
            "warp_chunks": args.warp_chunks,
            "native_iterations": args.native_iterations,
            "around": args.around,
        },
        "complete": False,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    print(f"{'task':<18} {'backend':<8} {'dev':>3} {'pop':>6} {'steps/s':>12} {'s/gen':>9} {'compile s':>9}")
    for task in tasks:
        for backend in args.backends:
            pops = args.populations
            if backend == "native":
                pops = args.native_populations or [p for p in args.populations if p <= 4096]
            counts = (args.devices or [None]) if backend == "mjx" else [None]
            chunks = args.warp_chunks if backend == "mjx-warp" else [None]
            caps = args.native_iterations if backend == "native" else [None]
            for devices, chunk, cap in itertools.product(counts, chunks, caps):
                for pop in pops:
                    height = min(args.height, task.max_box_height)
                    row = measure(
                        task, backend, pop, args.repeats, args.num_points, height, devices, chunk, cap, around
                    )
                    rows.append(row)
                    name = (
                        row["backend"]
                        + (f"/{row['warp_chunk']}" if chunk else "")
                        + (f"/it{cap}" if cap else "")
                    )
                    print(
                        f"{row['task']:<18} {name:<8} {row['devices']:>3} {pop:>6} "
                        f"{row['steps_per_s']:>12.4g} {row['seconds_per_generation']:>9.3f} "
                        f"{row['compile_s']:>9.1f}",
                        flush=True,
                    )
                    # Each row is saved as it comes: a run stopped by a time limit keeps its rows.
                    _save(args.out, result)
    add_scaling(rows)
    result["complete"] = True
    _save(args.out, result)
    plot(rows, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
