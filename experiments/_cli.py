"""The command line shared by the experiments: parse, build the config, run, report.

No algorithm lives here: the library runs the search, this file only wires
flags to a :class:`~mjx_curriculum.CurriculumConfig` and writes the run folder
(layout in ``docs/outputs.md``).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import sys
import tempfile
from pathlib import Path

from experiments._args import AUTO_MJX_MIN_ROLLOUTS, build_parser
from experiments._terminal import ProgressBar, install_stopper, mujoco_log_to, report_mujoco_log
from experiments.presets import PRESETS, task_preset

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = ["build_parser", "main", "resolve_config", "resolve_task"]


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _auto_backend(args, task, mc) -> str:
    """``--backend auto``: MJX on an accelerator for wide generations, the native rollout otherwise."""
    machine = mc.default_backend()
    if machine != "mjx":
        return machine
    preset = PRESETS[args.preset]
    population = (
        args.population
        or task_preset(args.preset, task.name).get("mjx", {}).get("population")
        or preset.get("mjx", {}).get("population")
        or preset.get("population")
    )
    if population is None:
        num_points = args.num_points or preset["num_points"]
        population = mc.default_population(num_points * task.action_dim)
    rollouts = (args.episodes or 1) + int(bool(args.robust_gate))
    return "mjx" if population * rollouts >= AUTO_MJX_MIN_ROLLOUTS else "native"


def resolve_task(args, task):
    """The task with the flags' (or the preset's) episode length and success-test contact limit.

    Sets ``args.max_body_contact`` to the value used (``None``: not tested), which the run folder
    records, as it does ``--end-off-box``. A resumed run takes both from its folder instead.
    """
    if args.duration is not None:
        task = dataclasses.replace(task, duration=args.duration)
    if args.max_body_contact is None and not args.resume:
        args.max_body_contact = task_preset(args.preset, task.name).get("max_body_contact")
    if args.max_body_contact == float("inf"):  # the test switched off
        args.max_body_contact = None
    if args.max_body_contact is not None:
        try:
            task = dataclasses.replace(task, max_body_contact=args.max_body_contact)
        except ValueError as e:
            _fail(str(e))
    if args.end_off_box:
        task = dataclasses.replace(task, end_off_box=True)
    return task


def _polish_config(args, mc):
    if args.polish_failed is None or args.polish_failed == 0:
        if args.polish_generations is not None or args.polish_population is not None:
            _fail("--polish-generations and --polish-population need --polish-failed N (N >= 1)")
        return None
    fields = {"limit": args.polish_failed}
    if args.polish_generations is not None:
        fields["generations"] = args.polish_generations
    if args.polish_population is not None:
        fields["population"] = args.polish_population
    try:
        return mc.polish.PolishConfig(**fields)
    except ValueError as e:
        _fail(str(e))


def resolve_config(args, task, mc):
    if args.preset not in PRESETS:
        _fail(f"unknown preset {args.preset!r}; valid presets: {', '.join(PRESETS)}")
    backend = args.backend
    if backend not in ("auto", "mjx", "native"):
        _fail(f"unknown backend {backend!r}; valid backends: auto, mjx, native")
    resolved_backend = _auto_backend(args, task, mc) if backend == "auto" else backend
    preset = dict(PRESETS[args.preset])
    preset.update(preset.pop(resolved_backend, {}))
    preset.pop("mjx", None)
    preset.pop("native", None)
    task_opts = task_preset(args.preset, task.name)
    preset.update(task_opts.get(resolved_backend, {}))
    heights = None
    if args.heights:
        heights = tuple(args.heights)
    elif args.stages is None and "heights" in task_opts:
        heights = tuple(task_opts["heights"])
    fields = {
        "stages": args.stages if args.stages is not None else preset.get("stages"),
        "heights": heights,
        "generations": args.generations if args.generations is not None else preset["generations"],
        "population": args.population if args.population is not None else preset["population"],
        "sigma": args.sigma if args.sigma is not None else preset["sigma"],
        "num_points": args.num_points if args.num_points is not None else preset["num_points"],
        "sigma_max": args.sigma_max,
        "strategy": args.strategy,
        "seed": args.seed,
        "backend": resolved_backend,
        "continue_on_failure": args.continue_on_failure
        if args.continue_on_failure is not None
        else preset.get("continue_on_failure", False),
        "stop_when_solved": args.stop_when_solved
        if args.stop_when_solved is not None
        else preset.get("stop_when_solved", False),
        "replay_gate": args.replay_gate,
        "replay_iterations": args.replay_iterations,
        "checkpoint_every": args.checkpoint_every
        if args.checkpoint_every is not None
        else preset.get("checkpoint_every"),
        "refine": _refine_config(args, mc),
        "polish_failed": _polish_config(args, mc),
        "check": _check_config(args, mc),
        "restart_patience": (args.restart_patience or None)
        if args.restart_patience is not None
        else task_opts.get("restart_patience"),
        "restart_sigma": args.restart_sigma,
        "restart_from": args.restart_from or task_opts.get("restart_from", "best"),
        "restart_tol": args.restart_tol
        if args.restart_tol is not None
        else task_opts.get("restart_tol", 0.0),
        "retime": args.retime if args.retime is not None else task_opts.get("retime", 0),
        "retime_failed": args.retime_failed
        if args.retime_failed is not None
        else task_opts.get("retime_failed", False),
        "split_failed": args.split_failed
        if args.split_failed is not None
        else task_opts.get("split_failed", 0),
        "split_min_step": args.split_min_step
        if args.split_min_step is not None
        else task_opts.get("split_min_step", 0.0),
        "backtrack": args.backtrack if args.backtrack is not None else task_opts.get("backtrack", 0),
        "fitness_options": _fitness_options(args, mc, preset.get("fitness", {}).get(task.name, {})),
    }
    if fields["fitness_options"].mjx_impl == "warp" and resolved_backend == "mjx":
        from mjx_curriculum import _warp

        if not _warp.available():
            _fail("--mjx-impl warp needs the warp-lang package: pip install 'mjx_curriculum[warp]'")
    if fields["sigma_max"] is None and preset.get("cap_at_sigma"):
        fields["sigma_max"] = fields["sigma"]
    if fields["heights"] is not None and args.stages is None:
        fields["stages"] = None  # the heights fix the number of stages
    try:
        config = mc.CurriculumConfig(**fields)
        config.stage_envs(task)
    except ValueError as e:
        _fail(str(e))
    return config


def _load_initial_knots(spec: str) -> np.ndarray:
    """Knots from ``FILE.npz:KEY`` or from a run folder's last solved curriculum stage."""
    path = Path(spec)
    if path.is_dir():
        try:
            stages = json.loads((path / "metrics.json").read_text())["curriculum"]["stages"]
            solved = [s["index"] for s in stages if s["success"]]
            if not solved:
                _fail(f"--init-from: {path} has no solved curriculum stage")
            return np.load(path / "best_knots.npz")[f"curriculum_stage{solved[-1]}_best_knots"]
        except (OSError, KeyError, TypeError, ValueError) as e:
            _fail(f"--init-from: cannot read a curriculum result in {path}: {e}")
    file, _, key = spec.rpartition(":")
    if not file or not key:
        _fail(f"--init-from must be FILE.npz:KEY or a run folder, got {spec!r}")
    try:
        return np.load(file)[key]
    except (OSError, KeyError, ValueError) as e:
        _fail(f"--init-from: cannot read {key!r} from {file}: {e}")


def _fitness_options(args, mc, defaults):
    fields = dict(defaults)
    flags = {
        "position_weight": args.position_weight,
        "orientation_weight": args.orientation_weight,
        "joint_weight": args.joint_weight,
        "final_weight": args.final_weight,
        "settle_weight": args.settle_weight,
        "tilt_penalty": args.tilt_penalty,
        "speed_penalty": args.speed_penalty,
        "contact_penalty": args.contact_penalty,
        "end_box_penalty": args.end_box_penalty,
        "episodes": args.episodes,
        "height_noise": args.height_noise,
        "friction_noise": args.friction_noise,
        "force_noise": args.force_noise,
        "mass_noise": args.mass_noise,
        "robust_score": args.robust_score,
        "robust_quantile": args.robust_quantile,
        "robust_gate": args.robust_gate,
        "sample": args.sample,
        "mjx_impl": args.mjx_impl,
        "iterations": args.solver_iterations,
        "native_iterations": args.native_iterations,
    }
    fields.update({k: v for k, v in flags.items() if v is not None})
    try:
        return mc.FitnessOptions(**fields)
    except ValueError as e:
        _fail(str(e))


def _refine_config(args, mc):
    flags = {
        "steps": args.refine_steps,
        "learning_rate": args.refine_lr,
        "optimizer": args.refine_optimizer,
        "smoothness_weight": args.refine_smoothness,
        "gradient_window": args.refine_window,
        "max_grad_norm": args.refine_clip,
        "mode": args.refine_mode,
    }
    given = {k: v for k, v in flags.items() if v is not None}
    if not given:
        return None
    try:
        return mc.RefineConfig(**given)
    except ValueError as e:
        _fail(str(e))


def _check_config(args, mc):
    flags = {
        "episodes": args.check_episodes,
        "height_noise": args.check_height_noise,
        "friction_noise": args.check_friction_noise,
        "force_noise": args.check_force_noise,
        "mass_noise": args.check_mass_noise,
    }
    given = {k: v for k, v in flags.items() if v is not None}
    if args.no_check:
        if given:
            _fail("--no-check cannot be combined with --check-* options")
        return None
    try:
        return mc.CheckConfig(**given)
    except ValueError as e:
        _fail(str(e))


def _writable_folder(folder: Path, what: str) -> None:
    """Make ``folder`` if missing and check that it takes files; else fail naming ``what``.

    The probe file is private to this call (``tempfile``): runs started together may share a
    folder, a ``--compile-cache`` above all, and must not remove each other's probe.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        _fail(f"cannot write to {what}{folder}: {e.strerror or e}")


def _use_compile_cache(folder: Path, jax) -> None:
    """Point jax's persistent compilation cache at ``folder`` (made if missing), before any compile."""
    _writable_folder(folder, "the --compile-cache folder ")
    jax.config.update("jax_compilation_cache_dir", str(folder))


def _prepare_out(args, task_name: str) -> Path:
    out = args.out or Path("runs") / f"{task_name}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    if args.resume:
        if not (out / "config.json").is_file():
            _fail(f"--resume needs a run folder with config.json; {out} has none")
        return out
    if out.exists() and any(out.iterdir()):
        _fail(f"{out} is not empty; pass --resume to continue it or choose another --out")
    _writable_folder(out, "")
    return out


def _media(out: Path, name: str, result, fitness, task, mc) -> list[str]:
    from mjx_curriculum import render

    stage = result.last_solved() or result.stages[-1]
    env = mc.EnvParams(**stage.env)
    fps = 25
    stride = max(1, round(1 / (fps * task.control_dt)))
    m = fitness.metrics(np.asarray(stage.best_knots)[None], env, trajectory=True, stride=stride)
    tag = f"{name}_stage{stage.index}"
    # The pictures' own states and the controls that made them, for a viewer replay
    # (mjx_curriculum.check.replay_controls); written before rendering, which may fail.
    np.savez(
        out / f"{tag}_rollout.npz",
        qpos=np.asarray(m.trajectory[0]),
        ctrl=np.asarray(m.controls[0]),
        frame_dt=np.float64(stride * task.control_dt),
        control_dt=np.float64(task.control_dt),
        **{f"env_{k}": np.float64(v) for k, v in stage.env.items()},
    )
    files = [f"{tag}_rollout.npz"]
    try:
        frames = render.render_frames(task, np.asarray(m.trajectory[0]), env)
    except Exception as e:  # no OpenGL here: the run's results stand, only its pictures are missing
        print(
            f"warning: no {name} video or filmstrip: offscreen rendering failed "
            f"({type(e).__name__}: {e}); MUJOCO_GL={os.environ.get('MUJOCO_GL')}, or pass --no-video",
            file=sys.stderr,
        )
        return files
    render.save_gif(frames, out / f"{tag}.gif", fps)
    render.filmstrip(frames, out / f"{tag}_filmstrip.png")
    return [*files, f"{tag}.gif", f"{tag}_filmstrip.png"]


def _native_jax_on_cpu(args) -> bool:
    """Keep a native run's JAX (CMA-ES, a few small matrices a generation) off any accelerator.

    The physics of a native run is MuJoCo's C rollout; on a GPU host its JAX would otherwise reserve
    most of the card's memory and fail beside another process that uses it. Only before JAX starts
    (this process's first import) and only where the user has not chosen ``JAX_PLATFORMS``. Returns
    whether it pinned JAX to the CPU.
    """
    backend = args.backend
    if args.resume and args.out is not None:
        try:
            backend = json.loads((args.out / "config.json").read_text())["config"]["backend"]
        except (OSError, ValueError, KeyError, TypeError):
            return False  # _prepare_out reports a missing or broken folder
    if backend != "native" or "JAX_PLATFORMS" in os.environ or "jax" in sys.modules:
        return False
    os.environ["JAX_PLATFORMS"] = "cpu"
    return True


def _status(args, task_name: str) -> int:
    """``--status``: the run folder's progress, from its checkpoints; nothing runs."""
    if args.out is None:
        _fail("--status needs --out, the run folder to look at")
    if not (args.out / "config.json").is_file():
        _fail(f"--status needs a run folder with config.json; {args.out} has none")
    try:
        saved = json.loads((args.out / "config.json").read_text())
    except ValueError as e:
        _fail(f"{args.out / 'config.json'} is not JSON: {e}")
    if saved.get("task") != task_name:
        _fail(f"{args.out} holds a {saved.get('task')} run, not {task_name}")
    # It only reads files: never take a GPU from the run that writes them.
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import mjx_curriculum as mc
    from experiments._status import status_lines

    config = mc.CurriculumConfig.from_dict(saved["config"])
    task, _ = mc.tasks.with_action_map(mc.tasks.get(task_name), saved.get("action_map", "mirrored"))
    k = config.generations
    baseline = config.baseline_generations(task)
    print(
        f"{args.out}: {task_name}, preset {saved['preset']}, backend {config.backend}, population "
        f"{config.resolved_population(task)}, seed {config.seed}, action map {saved.get('action_map', 'mirrored')}"
    )
    skip = [n for n in ("curriculum", "baseline") if saved.get(f"skip_{n}")]
    for line in status_lines(args.out, k, baseline, skip):
        print(line)
    return 0


def _write_stopped(out, task, config, args, initial, curriculum) -> None:
    """A stopped run's metrics.json, best_knots.npz and curves.png: what its checkpoints hold (the
    stages finished and the one in flight), so a run cut short by a time limit leaves its results."""
    import jax

    import mjx_curriculum as mc
    from mjx_curriculum import report

    try:
        runs = {}
        for name, skipped in (("curriculum", args.skip_curriculum), ("baseline", args.skip_baseline)):
            if name == "curriculum" and curriculum is not None:
                runs[name] = curriculum  # it ended before the stop
            elif not skipped:
                folder = out / "checkpoints" / name
                runs[name] = mc.stopped_result(task, config, folder, name, initial_knots=initial)
            else:
                runs[name] = None
        if all(r is None for r in runs.values()):
            return  # stopped before the first save: nothing to report
        report.write_metrics(
            out, task.name, jax.devices()[0].device_kind, runs["curriculum"], runs["baseline"], stopped=True
        )
        names = " vs ".join(n for n, r in runs.items() if r is not None)
        report.plot_curves(
            out / "curves.png", runs["curriculum"], runs["baseline"], title=f"{task.name}: {names} (stopped)"
        )
        for result in runs.values():
            if result is not None:
                print(report.summary_table(result), file=sys.stderr)
        print(
            f"wrote metrics.json, best_knots.npz, curves.png (to the last checkpoint) to {out}",
            file=sys.stderr,
        )
    except Exception as e:  # the checkpoints and the resume command matter more than these files
        print(f"warning: no metrics.json for the stopped run ({type(e).__name__}: {e})", file=sys.stderr)


def main(task_name: str, description: str, argv=None) -> int:
    parser = build_parser(task_name, description)
    args = parser.parse_args(argv)
    if args.status:
        return _status(args, task_name)
    _native_jax_on_cpu(args)
    import jax

    if args.compile_cache is not None:
        _use_compile_cache(args.compile_cache, jax)
    import mjx_curriculum as mc
    from mjx_curriculum import report

    task = resolve_task(args, mc.tasks.get(task_name))
    out = _prepare_out(args, task_name)
    own_action_dim = task.action_dim
    if args.resume:
        saved = json.loads((out / "config.json").read_text())
        if args.action_map is not None and args.action_map != saved.get("action_map", "mirrored"):
            _fail(f"--action-map {args.action_map}: {out} was run with {saved.get('action_map', 'mirrored')}")
        task, _ = mc.tasks.with_action_map(task, saved.get("action_map", "mirrored"))
        if saved.get("max_body_contact") is not None:
            task = dataclasses.replace(task, max_body_contact=saved["max_body_contact"])
        task = dataclasses.replace(task, end_off_box=bool(saved.get("end_off_box", False)))
        config = mc.CurriculumConfig.from_dict(saved["config"])
        if args.backtrack is not None and args.backtrack != config.backtrack:
            # The one setting a resume may change: it acts only where the run would end.
            try:
                config = dataclasses.replace(config, backtrack=args.backtrack)
            except ValueError as e:
                _fail(str(e))
            print(
                f"backtracks: {saved['config'].get('backtrack', 0)} -> {config.backtrack} (saved to config.json)"
            )
            saved["config"] = config.to_dict()
            (out / "config.json").write_text(json.dumps(saved, indent=2))
        args.skip_curriculum, args.skip_baseline = saved["skip_curriculum"], saved["skip_baseline"]
        args.no_video = args.no_video or saved.get("no_video", False)
        initial = saved.get("initial_knots")
    else:
        task, lift = mc.tasks.with_action_map(task, args.action_map or "mirrored")
        config = resolve_config(args, task, mc)
        initial = _load_initial_knots(args.init_from) if args.init_from else None
        shape = (config.num_points, task.action_dim)
        mirrored_shape = (config.num_points, own_action_dim)
        if initial is not None and task.action_dim != own_action_dim and np.shape(initial) == mirrored_shape:
            # Knots of the task's own (mirrored) map: the same controls through the independent one.
            initial = np.asarray(initial) @ lift.T
            print(f"--init-from: {own_action_dim}-D knots carried to the {task.action_dim}-D action map")
        if initial is not None and np.shape(initial) != shape:
            _fail(f"--init-from knots have shape {np.shape(initial)}, this run needs {shape}")
        saved = {
            "task": task_name,
            "preset": args.preset,
            "config": config.to_dict(),
            "skip_curriculum": args.skip_curriculum,
            "skip_baseline": args.skip_baseline,
            "no_video": args.no_video,
            "device": jax.devices()[0].device_kind,
            "duration": task.duration,
            "max_body_contact": args.max_body_contact,
            "end_off_box": task.end_off_box,
            "action_map": args.action_map or "mirrored",
            "initial_knots": None if initial is None else np.asarray(initial).tolist(),
        }
        (out / "config.json").write_text(json.dumps(saved, indent=2))
    population = config.resolved_population(task)
    print(
        f"task {task.name}: T = {task.duration} s, {task.num_steps} control steps of {task.control_dt} s; "
        f"action map {saved.get('action_map', 'mirrored')} ({task.action_dim}-D)"
    )
    if np.isfinite(task.max_body_contact):
        print(f"success test: the torso may touch the box for at most {task.max_body_contact} s")
    if task.end_off_box:
        print("success test: no part of the robot may touch the box in the last state")
    impl = f" ({config.fitness_options.mjx_impl})" if config.backend == "mjx" else ""
    print(f"backend {config.backend}{impl} on {jax.devices()[0].device_kind}; preset {saved['preset']}")
    print(f"stages {len(config.resolved_heights(task))} heights {list(config.resolved_heights(task))}")
    print(
        f"generations/stage {config.generations}, population {population}, sigma {config.sigma}, "
        f"strategy {config.strategy}, N {config.num_points}, seed {config.seed}"
    )
    fo = config.fitness_options
    print(
        f"utility weights: position {fo.position_weight}, orientation {fo.orientation_weight}, "
        f"joints {fo.joint_weight}, final state +{fo.final_weight}, settle window +{fo.settle_weight}, tilt penalty {fo.tilt_penalty}, speed penalty {fo.speed_penalty}, contact penalty {fo.contact_penalty}, end box penalty {fo.end_box_penalty}; states sampled at {fo.sample}; sigma_max {config.sigma_max}; "
        f"stop when solved {config.stop_when_solved}"
        + (
            "; success gated on the C replay"
            if config.replay_gate and (config.backend == "mjx" or config.replay_iterations is not None)
            else ""
        )
        + (f"; C replays at {config.replay_iterations} solver iterations" if config.replay_iterations else "")
        + (f"; solver iterations {fo.iterations}" if fo.iterations is not None else "")
        + (
            f"; C MuJoCo at {fo.native_iterations} solver iterations"
            if fo.iterations is None and fo.native_iterations is not None
            else ""
        )
        + f"; restart after {config.restart_patience} "
        f"stalled generations (a rise of more than {config.restart_tol}) from the "
        f"{config.restart_from}; retime up to {config.retime} knot intervals"
        + (" (a failed best too)" if config.retime_failed and config.retime else "")
        + (f"; split a failed step up to {config.split_failed} times" if config.split_failed else "")
        + (
            f", into steps of at least {config.split_min_step}"
            if config.split_failed and config.split_min_step
            else ""
        )
        + (
            f"; back up up to {config.backtrack} times after an unrecovered failure"
            if config.backtrack
            else ""
        )
    )
    if config.polish_failed is not None:
        pc = config.polish_failed
        print(
            f"polish a solved stage's best before a failed step's retry, up to {pc.limit} times: "
            f"{pc.generations} generations, population {pc.population}, sigma {pc.sigma} (at most "
            f"{pc.sigma_max}), {pc.episodes} episodes with box heights +-{pc.height_noise} m, gated on the solved box"
        )
    if config.refine is not None:
        rc = config.refine
        print(
            f"refine: {rc.steps} {rc.optimizer} steps, lr {rc.learning_rate}, clip {rc.max_grad_norm}, "
            f"smoothness weight {rc.smoothness_weight}, gradient window {rc.gradient_window}, "
            f"{rc.mode} mode"
        )
    if not mc.robust.is_nominal(fo):
        print(
            f"robust: {fo.episodes} episodes per member, box height +-{fo.height_noise} m, friction "
            f"+-{fo.friction_noise}, force +-{fo.force_noise}, torso mass +-{fo.mass_noise}; "
            f"score {fo.robust_score}"
            + (f" {fo.robust_quantile}" if fo.robust_score == "quantile" else "")
            + (", gated on the nominal episode's success" if fo.robust_gate else "")
        )
    if config.check is not None:
        ck = config.check
        print(
            f"check of each stage's best: replay in C MuJoCo {ck.replay}; {ck.episodes} perturbed "
            f"episodes (box height +-{ck.height_noise} m, friction +-{ck.friction_noise}, force "
            f"+-{ck.force_noise}, torso mass +-{ck.mass_noise}; seed {ck.seed})"
        )
    print(f"output {out}")
    bar = ProgressBar(population * mc.robust.rollouts_per_member(fo) * task.num_steps * task.n_substeps)
    curriculum = baseline = None
    resume = f"Resume with:\n  python -m experiments.{task_name} --out {out} --resume"
    stopper, restore = install_stopper(mc.request_stop, farewell=resume)
    mujoco_log = out / "mujoco.log"
    with mujoco_log_to(mujoco_log):
        try:
            if not args.skip_curriculum:
                curriculum = mc.run_curriculum(
                    task,
                    config,
                    checkpoint_dir=out / "checkpoints" / "curriculum",
                    progress=bar,
                    initial_knots=initial,
                )
                bar.close()
            if not args.skip_baseline:
                if stopper.count:  # asked during the curriculum's last chunk: don't start the baseline
                    raise KeyboardInterrupt
                baseline = mc.run_baseline(
                    task, config, checkpoint_dir=out / "checkpoints" / "baseline", progress=bar
                )
                bar.close()
        except KeyboardInterrupt:
            bar.close()
            report_mujoco_log(mujoco_log)
            _write_stopped(out, task, config, args, initial, curriculum)
            print(f"\ninterrupted; checkpoints kept. {resume}", file=sys.stderr)
            return 130
        finally:
            restore()
    report.write_metrics(out, task.name, jax.devices()[0].device_kind, curriculum, baseline)
    runs = " vs ".join(
        n for n, r in (("curriculum", curriculum), ("direct CMA-ES", baseline)) if r is not None
    )
    report.plot_curves(out / "curves.png", curriculum, baseline, title=f"{task.name}: {runs}")
    files = ["config.json", "metrics.json", "best_knots.npz", "curves.png"]
    if not args.no_video:
        fitness = mc.make_fitness(task, config.num_points, config.backend, options=config.fitness_options)
        for name, result in (("curriculum", curriculum), ("baseline", baseline)):
            if result is not None:
                files += _media(out, name, result, fitness, task, mc)
    print()
    for result in (curriculum, baseline):
        if result is not None:
            print(report.summary_table(result))
            print()
    print(f"wrote {', '.join(files)} to {out}")
    report_mujoco_log(mujoco_log)
    return 0


import numpy as np  # noqa: E402  (after the MUJOCO_GL default is set)
