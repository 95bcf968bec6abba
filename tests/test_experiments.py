import dataclasses
import json
import os
import signal
import sys
import time

import jax
import jsonschema
import numpy as np
import pytest

import mjx_curriculum as mc
from experiments import _cli, _terminal, presets
from mjx_curriculum import report

FAST = [
    "--preset",
    "quick",
    "--generations",
    "2",
    "--population",
    "8",
    "--duration",
    "0.2",
    "--backend",
    "native",
]


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "laikago"
    assert _cli.main("laikago_jump", "test", [*FAST, "--out", str(out)]) == 0
    return out


def test_end_to_end_outputs(run_folder):
    metrics = json.loads((run_folder / "metrics.json").read_text())
    # The curriculum's media show its last solved stage, or its last stage when none was solved.
    stages = metrics["curriculum"]["stages"]
    solved = [s["index"] for s in stages if s["success"]]
    shown = solved[-1] if solved else stages[-1]["index"]
    for name in [
        "config.json",
        "metrics.json",
        "best_knots.npz",
        "curves.png",
        f"curriculum_stage{shown}.gif",
        f"curriculum_stage{shown}_filmstrip.png",
        "baseline_stage0.gif",
        "baseline_stage0_filmstrip.png",
        f"curriculum_stage{shown}_rollout.npz",
        "baseline_stage0_rollout.npz",
    ]:
        assert (run_folder / name).is_file(), name
        assert (run_folder / name).stat().st_size > 0
    metrics = json.loads((run_folder / "metrics.json").read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert metrics["curriculum"]["run"] == "curriculum" and metrics["baseline"]["run"] == "baseline"
    # The check is on by default: every stage's best was replayed and perturbed.
    for s in [*stages, *metrics["baseline"]["stages"]]:
        assert s["check"]["replay"]["utility"] == pytest.approx(s["best_utility"], abs=1e-4)
        assert s["check"]["perturbed"]["episodes"] == 16
    knots = np.load(run_folder / "best_knots.npz")
    assert knots["curriculum_stage0_best_knots"].shape == (20, 6)
    # The pictures' states and controls: a native run's controls replay them exactly in C MuJoCo.
    task = dataclasses.replace(mc.tasks.get("laikago_jump"), duration=0.2)
    for name in (f"curriculum_stage{shown}", "baseline_stage0"):
        with np.load(run_folder / f"{name}_rollout.npz") as z:
            stride = round(float(z["frame_dt"]) / float(z["control_dt"]))
            assert z["ctrl"].shape == (task.num_steps, 12)
            env = mc.EnvParams(**{k[4:]: float(z[k]) for k in z.files if k.startswith("env_")})
            qpos = mc.check.replay_controls(task, z["ctrl"], env)
            np.testing.assert_array_equal(qpos[::stride].astype(np.float32), z["qpos"])
    config = json.loads((run_folder / "config.json").read_text())
    assert config["config"]["population"] == 8


def test_resume_of_finished_run_reproduces_it(run_folder):
    before = json.loads((run_folder / "metrics.json").read_text())
    assert (
        _cli.main(
            "laikago_jump", "test", ["--out", str(run_folder), "--resume", "--no-video", "--duration", "0.2"]
        )
        == 0
    )
    after = json.loads((run_folder / "metrics.json").read_text())
    assert [s["best_utility"] for s in after["curriculum"]["stages"]] == [
        s["best_utility"] for s in before["curriculum"]["stages"]
    ]


def test_resume_may_raise_the_backtracks_and_saves_them(tmp_path, capsys):
    out = tmp_path / "cheetah"
    args = [*FAST, "--out", str(out), "--no-video", "--skip-baseline", "--heights", "0"]
    assert _cli.main("half_cheetah_jump", "test", args) == 0
    assert json.loads((out / "config.json").read_text())["config"]["backtrack"] == 0
    capsys.readouterr()
    resume = ["--out", str(out), "--resume", "--duration", "0.2"]
    assert _cli.main("half_cheetah_jump", "test", [*resume, "--backtrack", "2"]) == 0
    assert "backtracks: 0 -> 2 (saved to config.json)" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["config"]["backtrack"] == 2
    # A bad value is refused like any other, and the folder keeps its setting.
    with pytest.raises(SystemExit) as e:
        _cli.main("half_cheetah_jump", "test", [*resume, "--backtrack", "-1"])
    assert e.value.code == 2 and "backtrack" in capsys.readouterr().err
    assert json.loads((out / "config.json").read_text())["config"]["backtrack"] == 2


def test_cheetah_command_runs(tmp_path):
    out = tmp_path / "cheetah"
    args = [*FAST, "--out", str(out), "--no-video", "--skip-baseline"]
    assert _cli.main("half_cheetah_jump", "test", args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert metrics["baseline"] is None
    # A resume keeps the run's --no-video (a machine without OpenGL must not fail at the end).
    assert json.loads((out / "config.json").read_text())["no_video"] is True
    assert _cli.main("half_cheetah_jump", "test", ["--out", str(out), "--resume", "--duration", "0.2"]) == 0
    assert not list(out.glob("*.gif")) and not list(out.glob("*_filmstrip.png"))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--preset", "slow"], "unknown preset"),
        (["--strategy", "PSO"], "unknown strategy"),
        (["--heights", "-0.1", "0.2"], ">= 0"),
        (["--heights", "0.0", "0.3", "0.2"], "non-decreasing"),
        (["--population", "1"], "population"),
        (["--backend", "cuda"], "unknown backend"),
        (["--generations", "many"], "invalid int value"),
        (["--orientation-weight", "-1"], "orientation_weight"),
        (["--sample", "sometimes"], "sample"),
        (["--check-episodes", "-1"], "check episodes"),
        (["--check-mass-noise", "1.5"], "check mass_noise"),
        (["--no-check", "--check-episodes", "4"], "--no-check cannot"),
        (["--mass-noise", "-0.1"], "mass_noise"),
        (["--retime", "-1"], "retime"),
        (["--retime", "19"], "retime must be at most"),
        (["--split-failed", "-1"], "split_failed"),
        (["--split-min-step", "-0.01"], "split_min_step"),
        (["--backtrack", "-1"], "backtrack"),
        (["--polish-failed", "-1"], "polish limit"),
        (["--polish-failed", "1", "--polish-population", "1"], "polish population"),
        (["--polish-generations", "5"], "need --polish-failed"),
        (["--speed-penalty", "-2"], "speed_penalty"),
        (["--mjx-impl", "cuda"], "invalid choice"),
        (["--robust-gate"], "robust_gate needs perturbed episodes"),
        (["--replay-iterations", "0"], "replay_iterations"),
        (["--solver-iterations", "0"], "iterations"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit) as exc:
        _cli.main("laikago_jump", "test", [*FAST, "--out", str(tmp_path / "x"), *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_unwritable_out_exits_2(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        target = locked / "run"
        if os.access(locked, os.W_OK):  # root ignores permissions: use a path under a file instead
            (tmp_path / "file").write_text("")
            target = tmp_path / "file" / "run"
        with pytest.raises(SystemExit) as exc:
            _cli.main("laikago_jump", "test", [*FAST, "--out", str(target)])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert "cannot write" in err and len(err.splitlines()) == 1
    finally:
        os.chmod(locked, 0o700)


def test_status_of_a_finished_run(run_folder, capsys):
    metrics = json.loads((run_folder / "metrics.json").read_text())
    assert _cli.main("laikago_jump", "test", ["--status", "--out", str(run_folder)]) == 0
    out = capsys.readouterr().out
    stages = metrics["curriculum"]["stages"]
    solved = sum(s["success"] for s in stages)
    assert f"curriculum: {len(stages)} of {len(stages)} planned stages finished, {solved} solved" in out
    for s in stages:
        assert f"stage {s['index']} box {s['env']['box_height']:.4g} m: " in out
        assert f"after {s['generations']} generations, best {s['best_utility']:.3f}" in out
    assert "curriculum finished" in out and "baseline finished" in out and "metrics.json is written" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--status"], "--status needs --out"),
        (["--status", "--out", "nowhere"], "has none"),
    ],
)
def test_status_bad_input_exits_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main("laikago_jump", "test", argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and message in err and len(err.splitlines()) == 1


def test_status_of_another_tasks_folder_exits_2(run_folder, capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main("half_cheetah_jump", "test", ["--status", "--out", str(run_folder)])
    assert exc.value.code == 2 and "holds a laikago_jump run" in capsys.readouterr().err


def test_non_empty_out_without_resume_is_refused(run_folder, capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main("laikago_jump", "test", [*FAST, "--out", str(run_folder)])
    assert exc.value.code == 2
    assert "--resume" in capsys.readouterr().err


def test_help_explains(capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main("laikago_jump", "Laikago help text", ["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "--resume" in out and "Laikago help text" in out


def test_fast_preset_caps_sigma_at_its_start():
    import mjx_curriculum as mc

    task = mc.tasks.get("laikago_jump")
    args = _cli.build_parser("laikago_jump", "t").parse_args(["--backend", "native", "--sigma", "0.5"])
    config = _cli.resolve_config(args, task, mc)
    assert config.sigma == 0.5 and config.sigma_max == 0.5
    args = _cli.build_parser("laikago_jump", "t").parse_args(["--preset", "paper", "--backend", "native"])
    assert _cli.resolve_config(args, task, mc).sigma_max is None


def test_fast_preset_per_backend_and_task_options():
    import mjx_curriculum as mc

    parse = _cli.build_parser("laikago_jump", "t").parse_args
    laikago, cheetah = mc.tasks.get("laikago_jump"), mc.tasks.get("half_cheetah_jump")
    gpu = _cli.resolve_config(parse(["--backend", "mjx"]), laikago, mc)
    # The Laikago's own generations (and native population) beat the backend's split.
    assert (gpu.population, gpu.generations, gpu.checkpoint_every) == (2048, 300, 5)
    assert gpu.stop_when_solved and gpu.fitness_options.orientation_weight == 2.0
    native = _cli.resolve_config(parse(["--backend", "native"]), laikago, mc)
    assert (native.population, native.generations, native.checkpoint_every) == (256, 300, 10)
    cpu = _cli.resolve_config(parse(["--backend", "native"]), cheetah, mc)
    assert (cpu.population, cpu.generations) == (64, 150)
    assert cpu.heights is None and len(cpu.stage_envs(cheetah)) == 13
    assert cpu.fitness_options.orientation_weight == 1.0  # the Laikago's weights are its own
    assert cpu.fitness_options.settle_weight == 20.0 and cpu.fitness_options.tilt_penalty == 0.0
    assert cpu.sigma == 0.1 == cpu.sigma_max
    assert gpu.fitness_options.tilt_penalty == 100.0 and gpu.fitness_options.joint_weight == 0.25
    # A flag beats the preset; the paper preset keeps the paper's utility and runs every generation.
    flagged = _cli.resolve_config(parse(["--backend", "mjx", "--orientation-weight", "3"]), laikago, mc)
    assert flagged.fitness_options.orientation_weight == 3.0
    paper = _cli.resolve_config(parse(["--preset", "paper", "--backend", "mjx"]), laikago, mc)
    assert paper.fitness_options == mc.FitnessOptions() and not paper.stop_when_solved
    assert (paper.retime, paper.restart_patience) == (0, None)


def test_fast_preset_laikago_stage_starts_restarts_and_contact_limit():
    import mjx_curriculum as mc

    parse = _cli.build_parser("laikago_jump", "t").parse_args
    laikago, cheetah = mc.tasks.get("laikago_jump"), mc.tasks.get("half_cheetah_jump")
    steps = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.275, 0.30, 0.325, 0.35, 0.375, 0.40)
    for backend in ("mjx", "native"):
        config = _cli.resolve_config(parse(["--backend", backend]), laikago, mc)
        assert (config.retime, config.retime_failed, config.restart_patience) == (5, True, 50)
        assert (config.restart_from, config.restart_tol) == ("start", 1.0)
        # Six splits of a failed step, none into a step below 12.5 mm.
        assert (config.split_failed, config.split_min_step) == (6, 0.0125)
        fo = config.fitness_options
        assert (fo.speed_penalty, fo.contact_penalty) == (10.0, 10.0)
        # 50 mm steps up to 0.25 m, then 25 mm: twelve stages, the baseline on the last box.
        assert config.heights == steps
        envs = config.stage_envs(laikago)
        assert len(envs) == 12 and float(envs[-1].box_height) == pytest.approx(0.40)
    # --stages or --heights replace the preset's heights.
    three = _cli.resolve_config(parse(["--backend", "native", "--stages", "3"]), laikago, mc)
    assert three.heights is None and three.stages == 3
    given = _cli.resolve_config(parse(["--backend", "native", "--heights", "0", "0.2"]), laikago, mc)
    assert given.heights == (0.0, 0.2)
    paper = _cli.resolve_config(parse(["--preset", "paper", "--backend", "native"]), laikago, mc)
    assert (paper.heights, paper.restart_from) == (None, "best") and len(paper.stage_envs(laikago)) == 9
    plain = _cli.resolve_config(parse(["--backend", "native"]), cheetah, mc)
    assert (plain.retime, plain.retime_failed, plain.restart_patience) == (0, False, None)
    assert not _cli.resolve_config(parse(["--no-retime-failed"]), laikago, mc).retime_failed
    # The presets' switches can be turned either way.
    assert config.stop_when_solved and not config.continue_on_failure
    assert not _cli.resolve_config(parse(["--no-stop-when-solved"]), laikago, mc).stop_when_solved
    assert _cli.resolve_config(parse(["--continue-on-failure"]), laikago, mc).continue_on_failure
    quick = ["--preset", "quick", "--backend", "native"]
    assert _cli.resolve_config(parse(quick), laikago, mc).continue_on_failure
    assert not _cli.resolve_config(
        parse([*quick, "--no-continue-on-failure"]), laikago, mc
    ).continue_on_failure
    assert _cli.resolve_config(parse([*quick, "--stop-when-solved"]), laikago, mc).stop_when_solved
    assert not config.replay_gate
    assert _cli.resolve_config(parse([*quick, "--replay-gate"]), laikago, mc).replay_gate
    assert _cli.resolve_config(parse(["--retime-failed", "--retime", "2"]), cheetah, mc).retime_failed
    assert (plain.fitness_options.speed_penalty, plain.fitness_options.contact_penalty) == (0.0, 0.0)
    assert plain.split_failed == 0
    assert _cli.resolve_config(parse(["--split-failed", "3"]), laikago, mc).split_failed == 3
    assert plain.split_min_step == 0.0
    assert not config.fitness_options.robust_gate
    gated = _cli.resolve_config(
        parse(["--episodes", "4", "--height-noise", "0.01", "--robust-gate"]), laikago, mc
    )
    assert gated.fitness_options.robust_gate and gated.fitness_options.episodes == 4
    assert _cli.resolve_config(parse(["--split-min-step", "0.025"]), laikago, mc).split_min_step == 0.025
    assert _cli.resolve_config(parse(["--split-min-step", "0"]), laikago, mc).split_min_step == 0.0
    assert plain.backtrack == 0 and config.backtrack == 0
    assert _cli.resolve_config(parse(["--backtrack", "2"]), laikago, mc).backtrack == 2
    # 0 switches the preset's stage-start retiming and restarts off.
    off = _cli.resolve_config(parse(["--retime", "0", "--restart-patience", "0"]), laikago, mc)
    assert (off.retime, off.restart_patience) == (0, None)
    assert presets.task_preset("fast", "laikago_jump")["max_body_contact"] == 0.1
    assert presets.task_preset("paper", "laikago_jump") == {}


@pytest.mark.parametrize(
    "flags, limit",
    [
        ([], 0.1),
        (["--max-body-contact", "0.3"], 0.3),
        (["--max-body-contact", "inf"], None),
        (["--preset", "quick"], None),
    ],
)
def test_fast_preset_laikago_contact_limit_reaches_the_run(tmp_path, flags, limit):
    out = tmp_path / "run"
    rc = _cli.main(
        "laikago_jump",
        "t",
        [
            *flags,
            "--backend",
            "native",
            "--population",
            "4",
            "--generations",
            "1",
            "--stages",
            "1",
            "--duration",
            "0.04",
            "--skip-baseline",
            "--no-video",
            "--no-check",
            "--out",
            str(out),
        ],
    )
    assert rc == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["max_body_contact"] == limit
    assert saved["end_off_box"] is False


def test_end_off_box_reaches_the_run_and_its_resume(tmp_path, capsys):
    out = tmp_path / "run"
    flags = ["--backend", "native", "--population", "4", "--generations", "2", "--stages", "1"]
    flags += ["--duration", "0.04", "--skip-baseline", "--no-video", "--no-check", "--out", str(out)]
    assert _cli.main("laikago_jump", "t", [*flags, "--end-off-box"]) == 0
    assert json.loads((out / "config.json").read_text())["end_off_box"] is True
    assert "no part of the robot may touch the box" in capsys.readouterr().out
    # A resume takes the test from the folder, not from its own flags.
    assert _cli.main("laikago_jump", "t", ["--out", str(out), "--resume"]) == 0
    assert "no part of the robot may touch the box" in capsys.readouterr().out


@pytest.mark.parametrize(
    "flags, on_gpu",
    [
        ([], "mjx"),  # fast: 2048 members
        (["--preset", "quick"], "native"),  # 32 members: latency-bound on a GPU
        (["--preset", "paper"], "native"),  # CMA-ES's default, 18
        (["--preset", "quick", "--population", "1024"], "mjx"),
        (["--population", "256"], "native"),
        (["--population", "256", "--episodes", "8"], "mjx"),  # 2048 rollouts a generation
    ],
)
def test_auto_backend_follows_the_generation_width(monkeypatch, flags, on_gpu):
    import mjx_curriculum as mc

    parse = _cli.build_parser("laikago_jump", "t").parse_args
    task = mc.tasks.get("laikago_jump")
    monkeypatch.setattr(mc, "default_backend", lambda: "mjx")  # as on a GPU host
    config = _cli.resolve_config(parse(flags), task, mc)
    assert config.backend == on_gpu
    if not flags:  # the preset's numbers follow the backend chosen
        assert config.population == 2048
    monkeypatch.setattr(mc, "default_backend", lambda: "native")  # a CPU host
    assert _cli.resolve_config(parse(flags), task, mc).backend == "native"
    assert _cli.resolve_config(parse([*flags, "--backend", "mjx"]), task, mc).backend == "mjx"


def test_mjx_impl_flag(monkeypatch, capsys):
    import mjx_curriculum as mc
    from mjx_curriculum import _warp

    parse = _cli.build_parser("laikago_jump", "t").parse_args
    task = mc.tasks.get("laikago_jump")
    monkeypatch.setattr(_warp, "available", lambda: True)
    config = _cli.resolve_config(parse(["--backend", "mjx", "--mjx-impl", "warp"]), task, mc)
    assert config.fitness_options.mjx_impl == "warp"
    assert _cli.resolve_config(parse(["--backend", "mjx"]), task, mc).fitness_options.mjx_impl == "jax"
    monkeypatch.setattr(_warp, "available", lambda: False)
    # The native backend never runs Warp; MJX with Warp missing is one clear line.
    assert _cli.resolve_config(parse(["--backend", "native", "--mjx-impl", "warp"]), task, mc)
    with pytest.raises(SystemExit) as exc:
        _cli.resolve_config(parse(["--backend", "mjx", "--mjx-impl", "warp"]), task, mc)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "warp-lang" in err and len(err.splitlines()) == 1


def test_init_from_run_folder_and_npz(run_folder, tmp_path, capsys):
    metrics = json.loads((run_folder / "metrics.json").read_text())
    args = [*FAST, "--no-video", "--skip-baseline", "--stages", "1"]
    np.savez(tmp_path / "k.npz", start=np.full((20, 6), 0.02, np.float32))
    out = tmp_path / "from_npz"
    assert (
        _cli.main(
            "laikago_jump", "test", [*args, "--init-from", f"{tmp_path / 'k.npz'}:start", "--out", str(out)]
        )
        == 0
    )
    stage0 = np.load(out / "best_knots.npz")["curriculum_stage0_initial_knots"]
    np.testing.assert_array_equal(stage0, np.full((20, 6), 0.02, np.float32))
    assert json.loads((out / "config.json").read_text())["initial_knots"][0][0] == pytest.approx(0.02)
    # Two stages of eight members cannot solve the jump: a folder without a solved stage is refused.
    assert not any(s["success"] for s in metrics["curriculum"]["stages"])
    with pytest.raises(SystemExit) as exc:
        _cli.main(
            "laikago_jump", "test", [*args, "--init-from", str(run_folder), "--out", str(tmp_path / "d")]
        )
    assert exc.value.code == 2 and "no solved curriculum stage" in capsys.readouterr().err
    # With a solved stage, its best knots are the start.
    solved_run = tmp_path / "solved_run"
    solved_run.mkdir()
    metrics["curriculum"]["stages"][0]["success"] = True
    (solved_run / "metrics.json").write_text(json.dumps(metrics))
    (solved_run / "best_knots.npz").write_bytes((run_folder / "best_knots.npz").read_bytes())
    np.testing.assert_array_equal(
        _cli._load_initial_knots(str(solved_run)),
        np.load(run_folder / "best_knots.npz")["curriculum_stage0_best_knots"],
    )
    for bad in (f"{tmp_path / 'k.npz'}:nokey", "nofile.npz:start", "justtext"):
        with pytest.raises(SystemExit) as exc:
            _cli.main("laikago_jump", "test", [*args, "--init-from", bad, "--out", str(tmp_path / "e")])
        assert exc.value.code == 2


def test_first_signal_asks_to_stop_and_a_second_stops_at_once():
    asked, stopped, now = [], [], [100.0]
    stopper = _terminal.Stopper(lambda: asked.append(True), clock=lambda: now[0])
    stopper(signal.SIGINT, None)  # no exception: the search stops at its next checkpoint
    assert asked == [True]
    now[0] += _terminal.REPEAT_WINDOW_S
    with pytest.raises(KeyboardInterrupt):
        stopper(signal.SIGINT, None)
    assert asked == [True]
    stopper = _terminal.Stopper(
        lambda: asked.append(True), stop_now=lambda: stopped.append(True), clock=lambda: now[0]
    )
    stopper(signal.SIGTERM)
    now[0] += 2.0
    stopper(signal.SIGINT)
    assert asked == [True, True] and stopped == [True]


def test_a_signal_delivered_twice_at_once_is_one_stop():
    # coreutils `timeout` signals the command and then its process group: the command may get the
    # signal twice, microseconds apart. That is one request to stop at the next checkpoint.
    asked, stopped, now = [], [], [5.0]
    stopper = _terminal.Stopper(
        lambda: asked.append(True), stop_now=lambda: stopped.append(True), clock=lambda: now[0]
    )
    stopper(signal.SIGINT)
    now[0] += 1e-5
    stopper(signal.SIGINT)
    now[0] += _terminal.REPEAT_WINDOW_S / 2
    stopper(signal.SIGTERM)
    assert asked == [True] and stopped == []
    now[0] += _terminal.REPEAT_WINDOW_S  # a deliberate second one, later
    stopper(signal.SIGINT)
    assert asked == [True] and stopped == [True]


def test_unwritable_compile_cache_exits_2(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exc:
        _cli.main(
            "laikago_jump",
            "test",
            [*FAST, "--out", str(tmp_path / "x"), "--compile-cache", str(tmp_path / "file" / "c")],
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--compile-cache" in err and len(err.splitlines()) == 1
    assert jax.config.jax_compilation_cache_dir is None  # refused before anything was changed


def test_runs_started_together_can_share_a_compile_cache_folder(tmp_path):
    # Two runs launched at once on one GPU host, one --compile-cache: each checks the folder takes
    # files. With one probe name for all, one run removed the other's probe and that run refused
    # the folder ("No such file or directory"). Threads race the check here as processes did.
    import threading

    cache, failures = tmp_path / "cache", []

    def check():
        for _ in range(300):
            try:
                _cli._writable_folder(cache, "the --compile-cache folder ")
            except SystemExit as e:
                failures.append(e)

    threads = [threading.Thread(target=check) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == [] and list(cache.iterdir()) == []


def test_compile_cache_is_written_and_then_read(tmp_path):
    """In processes of their own (jax reads the setting once, at its first compile): the first run
    stores its programs, the second, of the same shapes, loads them (jax's debug log says so for
    each) and stores nothing new."""
    import subprocess

    cache = tmp_path / "cache"
    flags = ["--backend", "native", "--population", "4", "--generations", "2", "--stages", "1"]
    flags += [
        "--duration",
        "0.04",
        "--skip-baseline",
        "--no-video",
        "--no-check",
        "--compile-cache",
        str(cache),
    ]
    env = dict(
        os.environ, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_DEBUG_LOG_MODULES="jax._src.compiler"
    )
    entries, hits = [], []
    for i in range(2):
        run = subprocess.run(
            [sys.executable, "-m", "experiments.laikago_jump", *flags, "--out", str(tmp_path / f"r{i}")],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        entries.append(sorted(p.name for p in cache.iterdir()))
        hits.append(run.stderr.count("Persistent compilation cache hit"))
    assert entries[0] and entries[1] == entries[0]
    # The first run loads only the programs it compiled twice itself; the second, the rest too.
    assert hits[1] > hits[0] + len(entries[0]) // 2, hits


def test_signals_are_answered_while_a_chunk_runs(tmp_path):
    """The main thread waits inside XLA for the whole chunk, where Python runs no signal handler:
    both signals must be answered before the chunk ends, the second by stopping at once."""
    import subprocess
    import sys

    out = tmp_path / "run"
    flags = ["--backend", "native", "--population", "8", "--generations", "40", "--stages", "1"]
    flags += ["--skip-baseline", "--no-video", "--no-check", "--checkpoint-every", "40"]  # one chunk
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.laikago_jump", *flags, "--out", str(out)],
        stderr=subprocess.PIPE,  # line-buffered in the child; stdout, to a pipe, is block-buffered
        stdout=subprocess.PIPE,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"},
    )
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith("[curriculum stage 0] gen 4/40"):
            proc.send_signal(signal.SIGINT)
        elif line.startswith("stopping at the next checkpoint"):
            time.sleep(_terminal.REPEAT_WINDOW_S + 0.2)  # sooner would be the first one repeated
            proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    err = "".join(seen)
    assert proc.returncode == 130, err
    assert "stopping at the next checkpoint" in err and "stopped now" in err and "--resume" in err, err
    assert "gen 40/40" not in err and "Traceback" not in err, err  # stopped inside the chunk
    assert f"output {out}" in proc.stdout.read()  # what it printed first is not lost with the process
    assert _cli.main("laikago_jump", "t", ["--out", str(out), "--resume"]) == 0  # from the start
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["curriculum"]["stages"][0]["generations"] == 40


def test_signal_keeps_the_checkpoint_and_resumes(tmp_path):
    """SIGTERM (a scheduler's stop; the SIGINT path is the same, above) finishes the chunk, saves it."""
    import subprocess
    import sys

    out = tmp_path / "run"
    flags = ["--backend", "native", "--population", "4", "--generations", "60", "--stages", "1"]
    flags += ["--duration", "0.04", "--skip-baseline", "--no-video", "--no-check", "--checkpoint-every", "2"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.laikago_jump", *flags, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    for line in proc.stderr:  # the progress lines: wait until the search runs
        if line.startswith("[curriculum stage 0] gen"):
            break
    # Two at once, as coreutils `timeout` may deliver its one (two kinds, so that the kernel cannot
    # merge them into one): still one stop at the next checkpoint.
    proc.send_signal(signal.SIGTERM)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "stopping at the next checkpoint" in err and "stopped now" not in err, err
    assert "--resume" in err and "Traceback" not in err and "Exception ignored" not in err
    assert any((out / "checkpoints" / "curriculum").iterdir())
    status = subprocess.run(
        [sys.executable, "-m", "experiments.laikago_jump", "--status", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    # Stopped inside stage 0 at a chunk's end: generations in chunks of 2.
    generation = int(status.split("now stage 0 box 0 m: generation ")[1].split()[0])
    assert 0 < generation < 60 and generation % 2 == 0, status
    assert "baseline: skipped" in status and "the run was stopped: metrics.json holds" in status
    # The stopped run's outputs: what its checkpoint held, the stage in flight included.
    metrics = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert metrics["stopped"] and metrics["baseline"] is None
    assert metrics["curriculum"]["stages"] == []
    assert metrics["curriculum"]["stopped"]["generation"] == generation
    assert (out / "curves.png").is_file()
    with np.load(out / "best_knots.npz") as z:
        assert z["curriculum_stopped_best_knots"].shape == (20, 6)
        assert len(z["curriculum_stopped_best_per_generation"]) == generation
    assert "wrote metrics.json, best_knots.npz, curves.png (to the last checkpoint)" in err
    assert _cli.main("laikago_jump", "t", ["--out", str(out), "--resume"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["curriculum"]["stages"][0]["generations"] == 60
    assert not metrics["stopped"] and metrics["curriculum"]["stopped"] is None


def test_no_opengl_is_a_warning_not_a_failure(tmp_path, monkeypatch, capsys):
    from mjx_curriculum import render

    def no_gl(*args, **kwargs):
        raise ImportError("Failed to import OpenGL backend (MUJOCO_GL='egl'): No module named 'OpenGL'")

    monkeypatch.setattr(render, "render_frames", no_gl)
    out = tmp_path / "run"
    args = [*FAST, "--skip-baseline", "--no-check", "--generations", "1", "--out", str(out)]
    assert _cli.main("half_cheetah_jump", "test", args) == 0
    err = capsys.readouterr().err
    assert "warning: no curriculum video" in err and "No module named 'OpenGL'" in err and "--no-video" in err
    assert (out / "metrics.json").is_file() and (out / "curves.png").is_file()
    assert not list(out.glob("*.gif"))
    assert len(list(out.glob("curriculum_stage*_rollout.npz"))) == 1  # the data needs no OpenGL


def test_mujoco_log_goes_to_the_run_folder_not_the_terminal(tmp_path, capfd, mujoco_warning):
    import mujoco

    diverge = mujoco_warning
    log = tmp_path / "mujoco.log"
    was = mujoco.MjLogConfig.get().logto_console
    with _terminal.mujoco_log_to(log):
        diverge()
        diverge()
    quiet = capfd.readouterr()
    assert "WARNING" not in quiet.out + quiet.err
    assert _terminal.count_warnings(log) == 2
    assert "Nan, Inf or huge value" in log.read_text()
    # Afterwards the console gets MuJoCo's log again, as before the block.
    assert mujoco.MjLogConfig.get().logto_console == was
    diverge()
    loud = capfd.readouterr()
    assert ("WARNING" in loud.out + loud.err) == was
    assert _terminal.count_warnings(tmp_path / "none.log") == 0


def test_plot_labels_keep_the_millimetres_of_a_box_height():
    from mjx_curriculum.report import _height_label

    assert [_height_label(h) for h in (0.0, 0.05, 0.275, 0.3, 0.4)] == [
        "0.00",
        "0.05",
        "0.275",
        "0.30",
        "0.40",
    ]


def test_plot_labels_name_every_stage_even_those_a_few_generations_wide():
    from types import SimpleNamespace

    from mjx_curriculum.report import _stage_labels

    def stage(height, generations):
        return SimpleNamespace(env={"box_height": height}, best_per_generation=np.zeros(generations))

    # 0.15 m solved by its start (no generation) at 750, then 1000 generations of 0.20 m from 750;
    # 0.25 m ran 5 generations: 0.30 m, wide, starts too close for a label of its own and shares it.
    stages = [stage(0.0, 160), stage(0.05, 100), stage(0.1, 490), stage(0.15, 0), stage(0.2, 1000)]
    stages += [stage(0.25, 5), stage(0.3, 1000)]
    assert _stage_labels(stages, 2755) == [
        (0, "0.00"),
        (160, "0.05"),
        (260, "0.10"),
        (750, "0.15, 0.20"),
        (1750, "0.25, 0.30"),
    ]
    # A narrow stage close to the last label shares it too.
    assert _stage_labels([stage(0.0, 1000), stage(0.05, 3), stage(0.1, 4)], 1007) == [
        (0, "0.00"),
        (1000, "0.05, 0.10"),
    ]
    # Three or more stages in one label: the first box and the last (a 9000-generation axis).
    stages = [stage(0.0, 120), stage(0.05, 90), stage(0.1, 0), stage(0.15, 10), stage(0.2, 1000)]
    assert _stage_labels(stages, 9000) == [(0, "0.00, 0.05"), (210, "0.10 … 0.20")]
    # 1.5 % of the axis apart is room for two labels.
    assert _stage_labels([stage(0.0, 15), stage(0.05, 985)], 1000) == [(0, "0.00"), (15, "0.05")]
    assert _stage_labels([stage(0.0, 14), stage(0.05, 986)], 1000) == [(0, "0.00, 0.05")]


def test_a_native_run_keeps_jax_on_the_cpu(run_folder, tmp_path, monkeypatch):
    parser = _cli.build_parser("laikago_jump", "test")
    # Restored after the test whatever the function sets: setenv records the original state.
    monkeypatch.setenv("JAX_PLATFORMS", "unset-by-test")
    monkeypatch.delenv("JAX_PLATFORMS")
    # JAX already started in this process: nothing to pin (the variable would change nothing).
    assert not _cli._native_jax_on_cpu(parser.parse_args(["--backend", "native"]))
    assert "JAX_PLATFORMS" not in os.environ
    monkeypatch.delitem(sys.modules, "jax")  # as in a fresh process
    assert not _cli._native_jax_on_cpu(parser.parse_args(["--backend", "mjx"]))
    assert not _cli._native_jax_on_cpu(parser.parse_args(["--backend", "auto"]))
    assert "JAX_PLATFORMS" not in os.environ
    # A resumed run follows its folder's backend, not the flag's default (run_folder is native).
    assert json.loads((run_folder / "config.json").read_text())["config"]["backend"] == "native"
    assert _cli._native_jax_on_cpu(parser.parse_args(["--out", str(run_folder), "--resume"]))
    assert os.environ["JAX_PLATFORMS"] == "cpu"
    # The user's own choice stands.
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    assert not _cli._native_jax_on_cpu(parser.parse_args(["--backend", "native"]))
    assert os.environ["JAX_PLATFORMS"] == "cuda"
    monkeypatch.delenv("JAX_PLATFORMS")
    assert _cli._native_jax_on_cpu(parser.parse_args(["--backend", "native"]))
    # A folder with no config: left to the folder check, which fails with its own message.
    monkeypatch.delenv("JAX_PLATFORMS")
    assert not _cli._native_jax_on_cpu(parser.parse_args(["--out", str(tmp_path), "--resume"]))


def test_independent_action_map_carries_mirrored_knots_and_its_resume_keeps_it(tmp_path, capsys):
    rng = np.random.default_rng(0)
    start = (0.1 * rng.standard_normal((20, 6))).astype(np.float32)
    np.savez(tmp_path / "k.npz", start=start)
    out = tmp_path / "run"
    flags = ["--backend", "native", "--population", "4", "--generations", "2", "--stages", "1"]
    flags += ["--duration", "0.04", "--skip-baseline", "--no-video", "--no-check", "--out", str(out)]
    init = ["--init-from", f"{tmp_path / 'k.npz'}:start"]
    assert _cli.main("laikago_jump", "t", [*flags, *init, "--action-map", "independent"]) == 0
    printed = capsys.readouterr().out
    assert (
        "6-D knots carried to the 12-D action map" in printed and "action map independent (12-D)" in printed
    )
    saved = json.loads((out / "config.json").read_text())
    assert saved["action_map"] == "independent"
    lifted = np.asarray(saved["initial_knots"])
    assert lifted.shape == (20, 12)
    # The right legs' hips take the mirrored action's hip with its sign flipped; all else is copied.
    laikago = mc.tasks.get("laikago_jump")
    np.testing.assert_allclose(lifted, start @ laikago.mirror.T, rtol=1e-6)
    np.testing.assert_allclose(lifted[:, 0], -start[:, 0], rtol=1e-6)  # FR hip (qpos order FR, FL, RR, RL)
    np.testing.assert_allclose(lifted[:, 3], start[:, 0], rtol=1e-6)  # FL hip
    np.testing.assert_allclose(lifted[:, 7], start[:, 4], rtol=1e-6)  # RR thigh: the rear thigh as is
    knots = np.load(out / "best_knots.npz")["curriculum_stage0_best_knots"]
    assert knots.shape == (20, 12)
    # A resume keeps the folder's map; asking it for another is refused.
    assert _cli.main("laikago_jump", "t", ["--out", str(out), "--resume"]) == 0
    assert "action map independent (12-D)" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        _cli.main("laikago_jump", "t", ["--out", str(out), "--resume", "--action-map", "mirrored"])
    assert e.value.code == 2 and "was run with independent" in capsys.readouterr().err
    # A bad map name is one line and exit code 2.
    with pytest.raises(SystemExit) as e:
        _cli.main("laikago_jump", "t", [*flags[:-1], str(tmp_path / "b"), "--action-map", "diagonal"])
    assert e.value.code == 2 and "--action-map" in capsys.readouterr().err
