import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path
from typing import ClassVar

import jax.numpy as jnp
import jsonschema
import numpy as np
import pytest

import mjx_curriculum as mc
from experiments._status import _run_lines
from mjx_curriculum import curriculum as cur
from mjx_curriculum import report
from mjx_curriculum import search as search_lib
from mjx_curriculum.config import SOLVED_CHECK_EVERY

TINY = dict(heights=(0.0, 0.05, 0.1), generations=3, population=8, backend="native", seed=3)


def _always_succeeds(task):
    """``task`` with a success test that every state passes."""
    return dataclasses.replace(
        task, success_radius=1e3, upright_angle=np.pi, clearance=-1e3, settle_speed=1e6, max_tilt=np.pi
    )


@pytest.fixture(scope="module")
def tiny_task(short_cheetah):
    return short_cheetah


@pytest.fixture(scope="module")
def tiny_result(tiny_task):
    config = mc.CurriculumConfig(**TINY, continue_on_failure=True)
    return mc.run_curriculum(tiny_task, config)


def test_runs_all_stages_and_reports(tiny_result):
    r = tiny_result
    assert [s.index for s in r.stages] == [0, 1, 2]
    assert [s.env["box_height"] for s in r.stages] == [0.0, 0.05, 0.1]
    for s in r.stages:
        assert s.best_per_generation.shape == (3,) and s.mean_per_generation.shape == (3,)
        assert s.best_knots.shape == (20, 6)
        # The stage's best is at least its warm start and at least every generation's best.
        assert s.best_utility >= s.initial_utility - 1e-4
        assert s.best_utility >= s.best_per_generation.max() - 1e-3
    assert r.compile_time > 0 and r.wall_time > r.compile_time
    json.dumps(r.summary())  # serialisable


def test_curves_best_so_far_counts_the_start_and_skips_diverged_generations(tiny_result):
    d = mc.fitness.DIVERGED_UTILITY
    got = report._best_so_far(-5.0, np.asarray([-6.0, -4.0, d, -4.5, -3.0]))
    np.testing.assert_array_equal(got, [-5.0, -4.0, -4.0, -4.0, -3.0])
    # A stage's last best-so-far is what the run reports as its best (within float32 rounding).
    for s in tiny_result.stages:
        line = report._best_so_far(s.initial_utility, s.best_per_generation)
        assert line[-1] == pytest.approx(s.best_utility, abs=1e-3)
        assert np.all(np.diff(line) >= 0)


def test_warm_start_passes_previous_best(tiny_result):
    stages = tiny_result.stages
    np.testing.assert_array_equal(stages[0].initial_knots, np.zeros((20, 6)))
    for prev, nxt in itertools.pairwise(stages):
        np.testing.assert_array_equal(nxt.initial_knots, prev.best_knots)


def test_strategy_init_uses_the_given_mean(tiny_task):
    config = mc.CurriculumConfig(**TINY)
    fitness = mc.make_fitness(tiny_task, 20, "native")
    search = search_lib.Search(tiny_task, config, fitness, "curriculum", 3)
    mean = jnp.arange(120, dtype=jnp.float32) / 100
    state = search.start(cur.jax.random.PRNGKey(0), mean, search.covariance_of(None), jnp.asarray(False))
    np.testing.assert_allclose(state.mean, mean)
    assert float(state.std) == pytest.approx(config.sigma)


def test_stop_rule(tiny_task):
    # Three generations of eight members cannot solve the jump: the run stops after stage 0.
    r = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**TINY))
    assert len(r.stages) == 1 and r.failed_stage == 0 and not r.solved


def test_baseline_budget_equals_curriculum(tiny_task, tiny_result):
    b = mc.run_baseline(tiny_task, mc.CurriculumConfig(**TINY, continue_on_failure=True))
    assert len(b.stages) == 1
    assert b.stages[0].generations == sum(s.generations for s in tiny_result.stages)
    assert b.population == tiny_result.population
    assert b.stages[0].env["box_height"] == 0.1
    assert b.env_steps == tiny_result.env_steps


def test_one_compilation_across_stages(tiny_task, compiled_names, count_compiles):
    counts = {}
    with count_compiles() as counter:
        config = mc.CurriculumConfig(**dict(TINY, seed=11), continue_on_failure=True)
        mc.run_curriculum(
            tiny_task, config, progress=lambda p: counts.setdefault(p.stage, []).append(counter.count)
        )
    names = compiled_names()
    # The generation chunk, the stage start and the best-member evaluation: each compiled once for 3 stages.
    assert names.count("jit(_advance)") == 1
    assert names.count("jit(_start)") == 1
    assert names.count("jit(metrics)") == 1
    # Nothing at all is compiled once stage 1 has begun.
    assert counts[2][-1] == counts[1][0]


def test_retimed_starts_and_failures_compile_nothing_after_the_first_stage(tiny_task, count_compiles):
    counts = {}
    with count_compiles() as counter:
        config = mc.CurriculumConfig(
            **dict(TINY, seed=13), continue_on_failure=True, retime=2, retime_failed=True
        )
        r = mc.run_curriculum(
            tiny_task, config, progress=lambda p: counts.setdefault(p.stage, []).append(counter.count)
        )
    assert all(s.final_retime is not None for s in r.stages)  # every stage failed and was retimed
    assert counts[2][-1] == counts[1][0]


def test_friction_and_force_axes_do_not_recompile(tiny_task, compiled_names):
    axes = (mc.EnvAxis("friction_scale", 1.0, 0.5), mc.EnvAxis("force_scale", 1.5, 1.0))
    config = mc.CurriculumConfig(**dict(TINY, seed=12), axes=axes, continue_on_failure=True)
    envs = config.stage_envs(tiny_task)
    assert [e.friction_scale for e in envs] == [1.0, 0.75, 0.5]
    assert [e.force_scale for e in envs] == [1.5, 1.25, 1.0]
    r = mc.run_curriculum(tiny_task, config)
    assert compiled_names().count("jit(_advance)") == 1
    assert r.stages[1].env["friction_scale"] == 0.75


def test_determinism(tiny_task, tiny_result):
    again = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**TINY, continue_on_failure=True))
    for a, b in zip(tiny_result.stages, again.stages, strict=False):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)
        np.testing.assert_array_equal(a.best_per_generation, b.best_per_generation)


@pytest.mark.parametrize("strategy", ["Sep_CMA_ES", "SNES"])
def test_strategies_by_name(tiny_task, strategy):
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=2), strategy=strategy)
    r = mc.run_curriculum(tiny_task, config)
    assert r.config["strategy"] == strategy
    assert np.all(np.isfinite(r.stages[0].best_per_generation))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"strategy": "PSO_X"}, "unknown strategy"),
        ({"population": 1}, "population"),
        ({"heights": (0.0, 0.2, 0.1)}, "non-decreasing"),
        ({"heights": (-0.1, 0.2)}, ">= 0"),
        ({"generations": 0}, "generations"),
        ({"sigma": 0.0}, "sigma"),
        ({"stages": 3, "heights": (0.0, 0.1)}, "stages"),
        ({"backend": "tpu"}, "backend"),
        ({"sigma_max": 0.1}, "sigma_max"),
        ({"sigma_max": 1.0, "strategy": "SNES"}, "SNES"),
        ({"sigma_min": 0.5}, "sigma_min"),
        ({"sigma_min": -1e-3}, "sigma_min"),
        ({"restart_patience": 0}, "restart_patience"),
        ({"restart_patience": 2.5}, "restart_patience"),
        ({"restart_sigma": -0.1}, "restart_sigma"),
        ({"restart_from": "home"}, "restart_from"),
        ({"restart_tol": -1.0}, "restart_tol"),
        ({"restart_tol": float("nan")}, "restart_tol"),
        ({"restart_sigma": 0.5, "sigma_max": 0.3}, "restart_sigma"),
        ({"split_failed": -1}, "split_failed"),
        ({"split_failed": True}, "split_failed"),
        ({"split_failed": 1.5}, "split_failed"),
        ({"split_min_step": -0.01}, "split_min_step"),
        ({"split_min_step": float("inf")}, "split_min_step"),
        ({"split_min_step": True}, "split_min_step"),
        ({"backtrack": -1}, "backtrack"),
        ({"backtrack": True}, "backtrack"),
        ({"backtrack": 1.5}, "backtrack"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mc.CurriculumConfig(**kwargs)


def test_default_population_and_heights(laikago):
    assert mc.default_population(120) == 18
    config = mc.CurriculumConfig()
    assert config.resolved_heights(laikago) == pytest.approx(tuple(np.arange(9) * 0.05))
    assert config.resolved_population(laikago) == 18
    assert mc.CurriculumConfig(stages=5).resolved_heights(laikago) == pytest.approx((0, 0.1, 0.2, 0.3, 0.4))
    with pytest.raises(ValueError, match="limit"):
        mc.CurriculumConfig(heights=(0.0, 2.0)).resolved_heights(laikago)


SCRIPT = textwrap.dedent(
    """
    import dataclasses, json, sys, time
    import mjx_curriculum as mc
    task = dataclasses.replace(mc.tasks.get("half_cheetah_jump"), duration=0.2)
    config = mc.CurriculumConfig(heights=(0.0, 0.05, 0.1), generations=4, population=8, backend="native",
                                 seed=5, continue_on_failure=True, checkpoint_every=1)
    slow = float(sys.argv[2])
    def progress(p):
        print("progress", p.stage, p.generation, flush=True)
        time.sleep(slow)
    r = mc.run_curriculum(task, config, checkpoint_dir=sys.argv[1], progress=progress)
    out = {"knots": [s.best_knots.tolist() for s in r.stages],
           "best": [s.best_per_generation.tolist() for s in r.stages]}
    open(sys.argv[3], "w").write(json.dumps(out))
    """
)


def _script_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_sigkill_and_resume_gives_identical_result(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    env = _script_env()
    # Uninterrupted reference.
    subprocess.run(
        [sys.executable, str(script), str(tmp_path / "ref_ckpt"), "0", str(tmp_path / "ref.json")],
        check=True,
        env=env,
        capture_output=True,
    )
    # Killed mid-stage-1, then resumed in the same folder.
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "ckpt"), "0.3", str(tmp_path / "a.json")],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    for line in proc.stdout:
        if line.startswith("progress 1 2"):
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "a.json").exists()
    resumed = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "ckpt"), "0", str(tmp_path / "a.json")],
        check=True,
        env=env,
        capture_output=True,
        text=True,
    )
    # It resumed in stage 1 rather than starting over.
    first = next(line for line in resumed.stdout.splitlines() if line.startswith("progress"))
    assert first.split()[1] == "1"
    assert json.loads((tmp_path / "a.json").read_text()) == json.loads((tmp_path / "ref.json").read_text())


def test_checkpoint_of_other_config_is_refused(tmp_path, tiny_task):
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=2))
    mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c")
    before = sorted(p.name for p in (tmp_path / "c").iterdir())
    other = dataclasses.replace(config, sigma=0.5)
    with pytest.raises(mc.checkpoint.CheckpointMismatchError, match="different config"):
        mc.run_curriculum(tiny_task, other, checkpoint_dir=tmp_path / "c")
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == before


def test_config_round_trips_through_json():
    config = mc.CurriculumConfig(
        heights=(0.0, 0.1),
        axes=(mc.EnvAxis("friction_scale", 1.0, 0.5),),
        fitness_options=mc.FitnessOptions(orientation_weight=3.0),
        population=8,
        restart_patience=5,
        restart_sigma=0.2,
        restart_from="start",
        restart_tol=0.5,
    )
    again = mc.CurriculumConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config


def test_sigma_history_and_cap(tiny_task):
    base = dict(TINY, heights=(0.0,), generations=6)
    free = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**base, sigma=0.3))
    capped = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**base, sigma=0.3, sigma_max=0.3))
    assert free.stages[0].sigma_per_generation.shape == (6,)
    assert np.all(capped.stages[0].sigma_per_generation <= 0.3 + 1e-6)
    assert np.all(free.stages[0].sigma_per_generation > 0)
    # The floor binds the same way: here free sigma shrinks; held at its start it can neither shrink nor grow.
    assert free.stages[0].sigma_per_generation[-1] < 0.29
    pinned = mc.run_curriculum(
        tiny_task, mc.CurriculumConfig(**base, sigma=0.3, sigma_min=0.3, sigma_max=0.3)
    )
    np.testing.assert_allclose(pinned.stages[0].sigma_per_generation, 0.3, rtol=1e-5)


def test_restart_on_stagnation(tiny_task, tmp_path):
    # Patience 1: every generation that does not beat the best so far restarts the strategy at the
    # best, with the restart step size; the best itself is never lost.
    config = mc.CurriculumConfig(
        **dict(TINY, heights=(0.0,), generations=8), restart_patience=1, restart_sigma=0.05
    )
    checkpointed = dataclasses.replace(config, checkpoint_every=2)
    baseline = mc.run_baseline(tiny_task, checkpointed, checkpoint_dir=tmp_path / "b")
    for r in (mc.run_curriculum(tiny_task, config), baseline):
        s = r.stages[0]
        running = np.maximum.accumulate(np.concatenate([[s.initial_utility], s.best_per_generation]))
        stalled = s.best_per_generation <= running[:-1]
        assert stalled.any() and not stalled.all()  # the test exercises both branches
        assert s.restarts == int(stalled.sum())
        np.testing.assert_allclose(s.sigma_per_generation[stalled], 0.05, rtol=1e-5)
        assert np.all(np.abs(s.sigma_per_generation[~stalled] - 0.05) > 1e-4)
        assert s.best_utility >= running[-1] - 1e-3
        assert s.summary()["restarts"] == s.restarts
        assert mc.StageResult.from_json(s.to_json()).restarts == s.restarts
    # The checkpoint's progress record counts them too, for --status.
    _, progress = mc.checkpoint.read_progress(tmp_path / "b")
    assert progress["restarts"] == baseline.stages[0].restarts > 0
    in_flight = dict(progress, done=False, stage=0, generation=6)
    assert _run_lines("baseline", in_flight, 8)[-2].endswith(f", {progress['restarts']} restarts")
    # And the stage's remaining budget at the run's pace so far: 6 generations in 12 s after compile.
    paced = dict(in_flight, stages=[], wall_time=13.0, compile_time=1.0)
    assert _run_lines("baseline", paced, 8)[-1] == (
        "  at 2 s a generation so far, the stage's other 2 generations take at most 4 s"
    )
    assert "a generation so far" not in _run_lines("baseline", dict(paced, generation=8), 8)[-1]
    # Without it, no restarts (and the tiny run above with the default matches earlier behaviour).
    plain = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=8)))
    assert plain.stages[0].restarts == 0


def test_restart_from_start_begins_a_fresh_attempt(tiny_task):
    # A restart step size so small that every member after a restart is the anchor itself: from the
    # start, those generations score the start's utility; from the best, the best so far.
    base = dict(TINY, heights=(0.0,), generations=10, sigma=0.3)
    runs = {
        where: mc.run_curriculum(
            tiny_task,
            mc.CurriculumConfig(**base, restart_patience=1, restart_sigma=1e-5, restart_from=where),
        ).stages[0]
        for where in ("start", "best")
    }
    s, b = runs["start"], runs["best"]
    # Until the first restart both runs are one run (the same key stream, the same best so far).
    running = np.maximum.accumulate(np.concatenate([[s.initial_utility], s.best_per_generation]))
    n = int(np.argmax(s.best_per_generation <= running[:-1]))  # the first stalled generation
    assert s.best_per_generation[n] <= running[n] and n < 9 and s.restarts >= 1
    np.testing.assert_allclose(b.best_per_generation[: n + 1], s.best_per_generation[: n + 1], rtol=1e-6)
    best_so_far = running[n + 1]
    assert best_so_far > s.initial_utility + 0.1  # so "start" and "best" are told apart
    # The generation after the restart samples around the start, or around the best so far.
    np.testing.assert_allclose(s.best_per_generation[n + 1], s.initial_utility, atol=1e-2)
    np.testing.assert_allclose(b.best_per_generation[n + 1], best_so_far, atol=1e-2)
    assert s.best_utility >= best_so_far - 1e-3  # the stage's best is kept


@pytest.mark.parametrize("where", ["best", "start"])
def test_restart_tol_restarts_a_search_that_only_creeps(tiny_task, where):
    # No rise can exceed a tolerance this large: the search restarts every `patience` generations
    # whatever it finds (from the start, an attempt's first generation sets its reference, so one
    # generation later); the stage's best is still kept.
    base = dict(TINY, heights=(0.0,), generations=8, restart_patience=2, restart_sigma=0.05)
    s = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**base, restart_from=where, restart_tol=1e6)).stages[
        0
    ]
    restarted = {"best": [1, 3, 5, 7], "start": [1, 4, 7]}[where]
    assert s.restarts == len(restarted)
    np.testing.assert_allclose(s.sigma_per_generation[restarted], 0.05, rtol=1e-5)
    assert s.best_utility >= s.best_per_generation.max() - 1e-3
    plain = mc.run_curriculum(tiny_task, mc.CurriculumConfig(**base, restart_from=where)).stages[0]
    assert plain.restarts < 4


def _judged_by(rule):
    """A ``Search`` whose nominal success is also ``rule(seen, is_start)``: ``seen`` counts the looks
    at these knots in this environment (this one included), ``is_start`` says whether they are the
    first knots looked at there (the stage's start: its warm start)."""

    class Judged(search_lib.Search):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen, starts, evaluate = {}, {}, self.evaluate

            def judged(knots, env):
                m = evaluate(knots, env)
                flags = []
                for k in np.asarray(knots):
                    key = (k.tobytes(), float(env.box_height))
                    seen[key] = seen.get(key, 0) + 1
                    start = starts.setdefault(float(env.box_height), k.tobytes()) == k.tobytes()
                    flags.append(rule(seen[key], start))
                return m._replace(success=m.success & np.asarray(flags))

            self.evaluate = judged

    return Judged


def test_stop_when_solved(tiny_task, monkeypatch, tmp_path):
    # A success test every state passes: each stage's start already succeeds, so the look before
    # the first generation ends every stage with none run.
    easy = _always_succeeds(tiny_task)
    config = dict(TINY, generations=6, checkpoint_every=2)
    at_once = mc.run_curriculum(easy, mc.CurriculumConfig(**config, stop_when_solved=True))
    assert [s.generations for s in at_once.stages] == [0, 0, 0] and at_once.solved
    assert all(s.best_per_generation.shape == (0,) for s in at_once.stages)
    for s in at_once.stages:
        np.testing.assert_array_equal(s.best_knots, s.initial_knots)
    assert at_once.env_steps == 0
    base = mc.run_baseline(easy, mc.CurriculumConfig(**config, stop_when_solved=True))
    assert [s.generations for s in base.stages] == [0]
    # A stage of no generations is a valid result, and the plot draws it (a marker at its start).
    metrics = json.loads(report.write_metrics(tmp_path, easy.name, "cpu", at_once, base).read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert report.plot_curves(tmp_path / "curves.png", at_once, base).stat().st_size > 0
    # Off (the default), every stage runs its K generations.
    full = mc.run_curriculum(easy, mc.CurriculumConfig(**config))
    assert [s.generations for s in full.stages] == [6, 6, 6]
    # A start that fails (and everything else succeeds): the stage ends at its first chunk
    # boundary whose best is not its start.
    monkeypatch.setattr(search_lib, "Search", _judged_by(lambda seen, start: not start))
    quick = mc.run_curriculum(easy, mc.CurriculumConfig(**config, stop_when_solved=True))
    assert [s.generations for s in quick.stages] == [2, 2, 2] and quick.solved
    assert all(s.best_per_generation.shape == (2,) for s in quick.stages)
    assert all(not np.array_equal(s.best_knots, s.initial_knots) for s in quick.stages)
    assert quick.env_steps == 6 * 8 * easy.num_steps * easy.n_substeps
    # Without checkpoint_every the best is looked at every SOLVED_CHECK_EVERY generations, not
    # only at the end of the stage (which would make the option do nothing).
    assert SOLVED_CHECK_EVERY == 10
    unchunked = dict(TINY, heights=(0.0, 0.05), generations=25)
    early = mc.run_curriculum(easy, mc.CurriculumConfig(**unchunked, stop_when_solved=True))
    assert [s.generations for s in early.stages] == [10, 10]
    assert mc.CurriculumConfig(**unchunked).chunk(25) == 25
    assert mc.CurriculumConfig(**unchunked, stop_when_solved=True).chunk(5) == 5


def test_initial_knots_start_stage_zero(tiny_task, tmp_path):
    start = np.full((20, 6), 0.05, np.float32)
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=2))
    r = mc.run_curriculum(tiny_task, config, initial_knots=start, checkpoint_dir=tmp_path / "a")
    np.testing.assert_array_equal(r.stages[0].initial_knots, start)
    fitness = mc.make_fitness(tiny_task, 20, "native")
    assert r.stages[0].initial_utility == pytest.approx(float(fitness(start[None], 0.0)[0]), abs=1e-5)
    # The start is part of the checkpoint's fingerprint: the same folder refuses other knots.
    with pytest.raises(mc.checkpoint.CheckpointMismatchError):
        mc.run_curriculum(tiny_task, config, initial_knots=start * 2, checkpoint_dir=tmp_path / "a")
    with pytest.raises(ValueError, match="initial_knots must have shape"):
        mc.run_curriculum(tiny_task, config, initial_knots=np.zeros((19, 6)))


def test_stop_when_solved_reports_the_evaluation_that_stopped(tiny_task, monkeypatch):
    # On a GPU, rollouts of a chaotic jump can differ from call to call: here every second look at
    # the same knots in the same environment says "failed". The stage must report the look that
    # stopped it, not contradict it with another. The start is looked at three times before the
    # first generation (its utility, the search's objective, the success look), so it succeeds.
    easy = _always_succeeds(tiny_task)
    config = mc.CurriculumConfig(**dict(TINY, generations=6, checkpoint_every=2), stop_when_solved=True)
    monkeypatch.setattr(search_lib, "Search", _judged_by(lambda seen, start: seen % 2 == 1))
    result = mc.run_curriculum(easy, config)
    assert [s.generations for s in result.stages] == [0, 0, 0] and result.solved
    # The same with looks at the start failing: each stage stops at a chunk boundary's first look
    # at a new best, and reports it.
    monkeypatch.setattr(search_lib, "Search", _judged_by(lambda seen, start: seen % 2 == 1 and not start))
    result = mc.run_curriculum(easy, config)
    assert [s.generations for s in result.stages] == [2, 2, 2] and result.solved


def test_ctrl_c_in_progress_callback_keeps_the_chunk(tiny_task, tmp_path):
    config = mc.CurriculumConfig(**dict(TINY, generations=6, checkpoint_every=2))

    def interrupt(p):
        if (p.stage, p.generation) == (0, 3):
            raise KeyboardInterrupt  # what Ctrl-C does when it lands inside the callback

    # A KeyboardInterrupt, not a runtime error from inside XLA.
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=interrupt)
    seen = []
    resumed = mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=seen.append)
    # The chunk that was running (generations 3 and 4) was finished and saved.
    assert (seen[0].stage, seen[0].generation) == (0, 5)
    reference = mc.run_curriculum(tiny_task, config)
    assert [s.generations for s in resumed.stages] == [s.generations for s in reference.stages]
    for a, b in zip(resumed.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)


def test_request_stop_ends_the_run_at_the_next_checkpoint(tiny_task, tmp_path):
    config = mc.CurriculumConfig(**dict(TINY, generations=6, checkpoint_every=2))
    seen = []

    def ask(p):
        seen.append((p.stage, p.generation))
        if (p.stage, p.generation) == (0, 3):
            mc.request_stop()  # what the CLI's signal handler does; no exception inside XLA

    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=ask)
    assert seen[-1] == (0, 4)  # the chunk in flight was finished, no more
    assert not search_lib.host.interrupted  # the request was answered
    resumed = []
    result = mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=resumed.append)
    assert (resumed[0].stage, resumed[0].generation) == (0, 5)
    reference = mc.run_curriculum(tiny_task, config)
    for a, b in zip(result.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)


def test_stopped_result_holds_the_finished_stages_and_the_stage_in_flight(tiny_task, tmp_path):
    config = mc.CurriculumConfig(**dict(TINY, generations=4, checkpoint_every=2, continue_on_failure=True))
    folder = tmp_path / "c"
    seen = []

    def ask(p):
        seen.append(p)
        if (p.stage, p.generation) == (1, 1):
            mc.request_stop()

    assert mc.stopped_result(tiny_task, config, folder) is None  # nothing saved yet
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, config, checkpoint_dir=folder, progress=ask)
    part = mc.stopped_result(tiny_task, config, folder)
    assert [s.index for s in part.stages] == [0] and part.stages[0].generations == 4
    st = part.stopped
    assert (st["stage"], st["generation"], st["generations"]) == (1, 2, 4)
    assert st["env"]["box_height"] == 0.05 and st["planned"] == 1
    assert st["best_per_generation"] == pytest.approx([p.best_utility for p in seen if p.stage == 1])
    assert st["best_utility"] == max(st["initial_utility"], *st["best_per_generation"])
    # The stage in flight's best member, from the checkpoint's carry, scores that best on its box
    # (a generation's member: it beats the stage's start).
    assert st["best_utility"] > st["initial_utility"]
    fitness = mc.make_fitness(tiny_task, 20, "native")
    assert st["best_knots"].shape == (20, 6)
    assert float(fitness(st["best_knots"][None], 0.05)[0]) == pytest.approx(st["best_utility"], abs=1e-4)
    assert part.env_steps == (4 + 2) * 8 * tiny_task.num_steps * tiny_task.n_substeps
    assert not part.solved and part.planned_stages == 3
    report.write_metrics(tmp_path, tiny_task.name, "cpu", part, None, stopped=True)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert metrics["stopped"] and metrics["curriculum"]["stopped"]["generation"] == 2
    # The curve and the knots are in the npz.
    assert not {"best_per_generation", "best_knots"} & set(metrics["curriculum"]["stopped"])
    with np.load(tmp_path / "best_knots.npz") as z:
        np.testing.assert_allclose(z["curriculum_stopped_best_per_generation"], st["best_per_generation"])
        np.testing.assert_array_equal(z["curriculum_stopped_best_knots"], st["best_knots"])
    row = report.summary_table(part).splitlines()[-2]  # after stage 0's row, before the totals
    assert row.split()[:5] == ["1", "0.050", f"{st['best_utility']:.2f}", "stopped", "2"], row
    assert report.summary_table(part).splitlines()[-1].startswith("stopped, failed at stage 0;")
    report.plot_curves(tmp_path / "curves.png", part, None)
    assert (tmp_path / "curves.png").stat().st_size > 0

    finished = mc.run_curriculum(tiny_task, config, checkpoint_dir=folder)
    again = mc.stopped_result(tiny_task, config, folder)  # the last save is the run's end
    assert again.stopped is None and again.env_steps == finished.env_steps
    assert [s.summary() for s in again.stages] == [s.summary() for s in finished.stages]
    with pytest.raises(ValueError, match="'curriculum' or 'baseline'"):
        mc.stopped_result(tiny_task, config, folder, "both")


def test_a_resumed_stage_keeps_the_time_it_ran_before(tiny_task, tmp_path, monkeypatch):
    # The first run's clock jumps `pause` seconds inside stage 0 (in its progress callback), then
    # the run stops; the resumed stage's wall time counts that time too, not only what ran after
    # the resume. A shifted clock, not a sleep, so the check does not hang on the machine's load.
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=6, checkpoint_every=2))
    pause = 1000.0
    shift = [0.0]
    monkeypatch.setattr(
        cur, "time", types.SimpleNamespace(perf_counter=lambda: time.perf_counter() + shift[0])
    )

    def jump_then_stop(p):
        if p.generation == 1:
            shift[0] = pause
        if p.generation == 3:
            mc.request_stop()

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=jump_then_stop)
    result = mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c")
    both_runs = time.perf_counter() - t0
    # Without the kept time the stage would have run for less than both runs took together.
    assert pause <= result.stages[0].wall_time <= pause + both_runs


def test_request_stop_between_runs_stops_the_next_before_its_first_chunk(tiny_task):
    seen = []
    mc.request_stop()
    try:
        with pytest.raises(KeyboardInterrupt):
            mc.run_baseline(tiny_task, mc.CurriculumConfig(**TINY), progress=seen.append)
    finally:
        mc.request_stop(False)
    assert seen == [] and not search_lib.host.interrupted
    mc.request_stop()
    mc.request_stop(False)  # withdrawn: the run goes on
    assert mc.run_baseline(tiny_task, mc.CurriculumConfig(**TINY), progress=seen.append).stages
    assert seen


def test_ctrl_c_wrapped_by_xla_is_a_keyboard_interrupt(tiny_task, monkeypatch):
    # Ctrl-C during a host callback (e.g. the native rollout) comes out of XLA as a runtime error.
    def search_raising(message):
        class Raising(search_lib.Search):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)

                def advance(*a, **k):
                    raise cur.jax.errors.JaxRuntimeError(message)

                self.advance = advance

        return Raising

    monkeypatch.setattr(
        search_lib, "Search", search_raising("INTERNAL: CpuCallback error: KeyboardInterrupt")
    )
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, mc.CurriculumConfig(**TINY))
    monkeypatch.setattr(search_lib, "Search", search_raising("INTERNAL: out of memory"))
    with pytest.raises(cur.jax.errors.JaxRuntimeError, match="out of memory"):
        mc.run_curriculum(tiny_task, mc.CurriculumConfig(**TINY))


def test_a_compile_that_fails_while_a_stop_is_pending_is_the_stop(tiny_task, tmp_path, monkeypatch):
    # A terminal's Ctrl-C reaches the whole process group: on a GPU the compiler's ptxas dies with
    # it and the compile fails. With a stop pending that failure is the stop, and the run resumes.
    config = mc.CurriculumConfig(**dict(TINY, generations=4, checkpoint_every=2), continue_on_failure=True)
    real = search_lib.Search

    class KilledCompiler(real):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            advance = self.advance

            def advance_or_fail(carry, env, stage, start, *a, **k):
                if int(stage) == 1:
                    mc.request_stop()
                    raise cur.jax.errors.JaxRuntimeError("INTERNAL: ptxas exited with non-zero error code 2")
                return advance(carry, env, stage, start, *a, **k)

            self.advance = advance_or_fail

    monkeypatch.setattr(search_lib, "Search", KilledCompiler)
    with pytest.raises(KeyboardInterrupt) as stop:
        mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c")
    assert "ptxas" in str(stop.value.__cause__)
    assert not search_lib.host.interrupted  # the request was answered
    monkeypatch.setattr(search_lib, "Search", real)
    seen = []
    resumed = mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=seen.append)
    assert (seen[0].stage, seen[0].generation) == (1, 1)  # from stage 1's saved start
    reference = mc.run_curriculum(tiny_task, config)
    assert [s.generations for s in resumed.stages] == [s.generations for s in reference.stages]
    for a, b in zip(resumed.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)


def test_a_resumed_run_compiles_the_generations_once(tiny_task, tmp_path, compiled_names):
    # A restored carry has a fresh one's types and placement, and every chunk's carry has the
    # same: a run compiles its generations once, and so does the run that resumes it, stages and
    # chunks after the resume included. (A population of its own: no program compiled by another
    # test is reused from jax's in-memory cache.)
    config = mc.CurriculumConfig(
        **dict(TINY, generations=4, checkpoint_every=2, population=10), continue_on_failure=True
    )

    def ask(p):
        if (p.stage, p.generation) == (1, 1):
            mc.request_stop()

    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=ask)
    assert compiled_names().count("jit(_advance)") == 1  # stage 0's two chunks and stage 1's first
    seen = []
    result = mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "c", progress=seen.append)
    assert (seen[0].stage, seen[0].generation) == (1, 3) and len(result.stages) == 3
    assert compiled_names().count("jit(_advance)") == 2


def test_stage_result_json_round_trip_and_older_records():
    arrays = {
        "best_knots": np.arange(6, dtype=np.float32).reshape(3, 2),
        "initial_knots": np.zeros((3, 2), np.float32),
        "best_per_generation": np.asarray([-3.0, -2.5], np.float32),
        "mean_per_generation": np.asarray([-4.0, -3.5], np.float32),
        "sigma_per_generation": np.asarray([0.1, 0.09], np.float32),
    }
    s = mc.StageResult(
        index=2,
        env={"box_height": 0.1},
        generations=2,
        best_utility=-2.5,
        success=True,
        initial_utility=-3.0,
        final_position=[1.0, 0.0, 0.5],
        goal_distance=0.1,
        uprightness=0.99,
        max_height=0.7,
        diverged=False,
        wall_time=1.5,
        end_speed=0.3,
        body_contact_time=0.02,
        restarts=1,
        retime={"shift": None},
        **arrays,
    )
    summary = s.summary()
    assert summary["wall_time_s"] == 1.5 and summary["body_contact_time_s"] == 0.02
    assert not set(arrays) & set(summary) and "wall_time" not in summary
    back = mc.StageResult.from_json(json.loads(json.dumps(s.to_json())))
    for f in dataclasses.fields(s):
        a, b = getattr(s, f.name), getattr(back, f.name)
        if f.name in arrays:
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b, f.name
    # A record written before the optional fields existed reads their defaults.
    old = {k: v for k, v in s.to_json().items() if k not in ("restarts", "retime", "body_contact_time_s")}
    older = mc.StageResult.from_json(old)
    assert (older.restarts, older.retime, older.body_contact_time) == (0, None, None)


def test_fingerprint_leaves_out_options_at_their_old_defaults(tmp_path, tiny_task, monkeypatch):
    # Run folders written before an option existed still resume: at its default it is not hashed.
    seen = []
    real = mc.checkpoint.fingerprint
    monkeypatch.setattr(mc.checkpoint, "fingerprint", lambda d: seen.append(d) or real(d))
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0,), generations=1))
    mc.run_curriculum(tiny_task, config, checkpoint_dir=tmp_path / "a")
    old = {"mjx_impl", "speed_penalty", "contact_penalty", "end_box_penalty"}
    assert not old & set(seen[-1]["fitness_options"])
    assert not {"retime", "split_failed", "split_min_step", "polish_failed", "replay_gate"} & set(seen[-1])
    assert "replay_iterations" not in seen[-1]
    # The replay's cap reaches the search only through the gate: hashed with the gate on, not off.
    mc.run_curriculum(
        tiny_task, dataclasses.replace(config, replay_iterations=20), checkpoint_dir=tmp_path / "d"
    )
    assert "replay_iterations" not in seen[-1]
    gated = dataclasses.replace(config, replay_iterations=20, replay_gate=True)
    mc.run_curriculum(tiny_task, gated, checkpoint_dir=tmp_path / "e")
    assert seen[-1]["replay_iterations"] == 20
    assert "end_off_box" not in seen[-1]  # a task's test at its old default
    # C MuJoCo's converged cap is hashed in new runs; a folder written before it read it as the
    # scene's, which is not hashed, so its old fingerprint holds.
    assert seen[0]["fitness_options"]["native_iterations"] == mc.NATIVE_ITERATIONS
    saved = config.to_dict()
    del saved["fitness_options"]["native_iterations"]
    before = mc.CurriculumConfig.from_dict(saved)
    assert before.fitness_options.native_iterations is None
    mc.run_curriculum(tiny_task, before, checkpoint_dir=tmp_path / "f")
    assert "native_iterations" not in seen[-1]["fitness_options"]
    # Not hashed at any value: it acts only where a run would end, so a resume may raise it.
    mc.run_curriculum(tiny_task, dataclasses.replace(config, backtrack=2), checkpoint_dir=tmp_path / "c")
    assert "backtrack" not in seen[-1]
    warp = dataclasses.replace(config, fitness_options=mc.FitnessOptions(mjx_impl="warp", warp_chunk=7))
    mc.run_curriculum(tiny_task, warp, checkpoint_dir=tmp_path / "b")
    assert seen[-1]["fitness_options"]["mjx_impl"] == "warp"
    # Speed only (the same states for any value): never hashed, so a resume may change it.
    assert "warp_chunk" not in seen[-1]["fitness_options"]


def _validate_metrics(task, result) -> None:
    """``result`` as a curriculum in ``metrics.json`` validates against the documented schema."""
    jsonschema.validate(
        {
            "schema_version": 1,
            "task": task.name,
            "device": "cpu",
            "curriculum": result.summary(),
            "baseline": None,
        },
        report.METRICS_SCHEMA,
    )


class _StepLimited(search_lib.Search):
    """A search whose success test also fails any box more than ``STEP`` m above the tallest one it
    has passed (every other state passes): a curriculum whose steps are too tall fails, and one whose
    steps are split in half succeeds. The tallest box is kept on the class, so that a run stopped and
    resumed sees one history."""

    STEP = 0.03
    tallest = 0.0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        evaluate, cls = self.evaluate, type(self)

        def limited(knots, env):
            m = evaluate(knots, env)
            h = float(env.box_height)
            ok = h <= cls.tallest + cls.step_from(cls.tallest) + 1e-9
            if ok and bool(np.all(m.success)):
                cls.tallest = max(cls.tallest, h)
            return m._replace(success=m.success & ok)

        self.evaluate = limited

    @classmethod
    def step_from(cls, height: float) -> float:
        """The tallest step that succeeds from a passed box of ``height``."""
        return cls.STEP


@pytest.fixture
def step_limited(tiny_task, monkeypatch):
    easy = _always_succeeds(tiny_task)
    monkeypatch.setattr(search_lib, "Search", _StepLimited)

    def reset():
        _StepLimited.tallest = 0.0

    reset()
    return easy, reset


def test_split_failed_inserts_the_midpoint_and_retries(step_limited):
    easy, _ = step_limited
    config = mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=3)
    r = mc.run_curriculum(easy, config)
    # 0.05 is one step too tall from 0: 0.025 is inserted, then 0.05 again; likewise 0.10 from 0.05.
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.025, 0.05, 0.1, 0.075, 0.1])
    assert [s.success for s in r.stages] == [True, False, True, True, False, True, True]
    assert [s.planned for s in r.stages] == [0, 1, None, 1, 2, None, 2]
    assert [s.index for s in r.stages] == list(range(7))
    assert r.solved and r.failed_stage is None and r.planned_stages == 3
    # An inserted stage starts from the last solved best, not the failed one; the retry from the
    # inserted stage's best.
    np.testing.assert_array_equal(r.stages[2].initial_knots, r.stages[0].best_knots)
    np.testing.assert_array_equal(r.stages[3].initial_knots, r.stages[2].best_knots)
    np.testing.assert_array_equal(r.stages[5].initial_knots, r.stages[3].best_knots)
    assert r.env_steps == 7 * 2 * 8 * easy.num_steps * easy.n_substeps
    assert "inserted by a split of a failed step: stage 2, 5" in report.summary_table(r)
    _validate_metrics(easy, r)


def test_split_failed_stops_when_its_splits_are_spent(step_limited):
    easy, reset = step_limited
    r = mc.run_curriculum(easy, mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=1))
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.025, 0.05, 0.1])
    assert not r.solved and r.failed_stage == 4  # the failure at 0.05 was recovered, 0.10's was not
    # Off (the default), the run stops at the first failure, as it always did.
    reset()
    off = mc.run_curriculum(easy, mc.CurriculumConfig(**dict(TINY, generations=2)))
    assert [s.success for s in off.stages] == [True, False] and off.failed_stage == 1
    # A first stage that fails has no solved stage to split from.
    reset()
    first = mc.run_curriculum(
        easy, mc.CurriculumConfig(**dict(TINY, heights=(0.05, 0.1), generations=2), split_failed=2)
    )
    assert len(first.stages) == 1 and first.failed_stage == 0


def test_a_failed_inserted_step_is_split_and_tried_again(step_limited, monkeypatch):
    easy, _ = step_limited
    monkeypatch.setattr(_StepLimited, "STEP", 0.0125)
    config = mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=2, split_min_step=0.0125)
    r = mc.run_curriculum(easy, config)
    # 0.05 fails from 0, so does the inserted 0.025; 0.0125 is inserted below it, then 0.025 again
    # (solved), then 0.05 again, which fails with the splits spent.
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.025, 0.0125, 0.025, 0.05])
    assert [s.success for s in r.stages] == [True, False, False, True, True, False]
    assert [s.planned for s in r.stages] == [0, 1, None, None, None, 1]
    lines = report.summary_table(r).splitlines()
    assert "  inserted by a split of a failed step: stage 2, 3" in lines
    assert "  an inserted step's box tried again: stage 4" in lines


def test_split_min_step_is_the_smallest_step_a_split_inserts(step_limited):
    easy, reset = step_limited
    # Half of the 0.05 m step is 0.025 m: a floor of 0.025 m still splits it (0.025 m inserted)...
    at = mc.run_curriculum(
        easy, mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=3, split_min_step=0.025)
    )
    assert [s.env["box_height"] for s in at.stages] == pytest.approx(
        [0.0, 0.05, 0.025, 0.05, 0.1, 0.075, 0.1]
    )
    assert at.solved
    # ...one of 0.026 m does not, and the run ends at the failed step with its splits unspent.
    reset()
    above = mc.run_curriculum(
        easy, mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=3, split_min_step=0.026)
    )
    assert [s.env["box_height"] for s in above.stages] == pytest.approx([0.0, 0.05])
    assert not above.solved and above.failed_stage == 1


def test_split_failed_gives_the_baseline_the_larger_budget(step_limited):
    easy, _ = step_limited
    b = mc.run_baseline(easy, mc.CurriculumConfig(**dict(TINY, generations=2), split_failed=2))
    assert b.stages[0].generations == 2 * (3 + 2)


def test_split_failed_survives_a_stop_and_resume(step_limited, tmp_path):
    easy, reset = step_limited
    config = mc.CurriculumConfig(**dict(TINY, generations=2, checkpoint_every=1), split_failed=3)
    reference = mc.run_curriculum(easy, config)

    def ask(p):
        if (p.stage, p.generation) == (3, 1):  # in the retry after the first split
            mc.request_stop()

    reset()
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(easy, config, checkpoint_dir=tmp_path / "c", progress=ask)
    result = mc.run_curriculum(easy, config, checkpoint_dir=tmp_path / "c")
    assert [s.env for s in result.stages] == [s.env for s in reference.stages]
    assert [s.planned for s in result.stages] == [s.planned for s in reference.stages]
    for a, b in zip(result.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)


class _TriesLimited(search_lib.Search):
    """A search whose success test at box ``h`` gives ``OUTCOMES[h]`` in turn to its first decisions
    there (looks and stage results: the evaluations ``judge`` makes), and passes every later one:
    a box may be solved only by a later attempt, such as a backtrack's. The counts are kept on the
    class, so that a run stopped and resumed sees one history."""

    OUTCOMES: ClassVar[dict] = {}
    judged: ClassVar[dict] = {}

    def judge(self, knots, env):
        m = super().judge(knots, env)
        h, cls = round(float(env.box_height), 6), type(self)
        n = cls.judged.get(h, 0)
        cls.judged[h] = n + 1
        outcomes = cls.OUTCOMES.get(h, [])
        return m._replace(success=m.success & (outcomes[n] if n < len(outcomes) else True))


@pytest.fixture
def tries_limited(tiny_task, monkeypatch):
    easy = _always_succeeds(tiny_task)
    monkeypatch.setattr(search_lib, "Search", _TriesLimited)

    def reset(outcomes):
        _TriesLimited.OUTCOMES = dict(outcomes)
        _TriesLimited.judged = {}

    return easy, reset


def test_backtrack_redoes_the_last_box_from_its_start_and_retries(tries_limited):
    easy, reset = tries_limited
    reset({0.05: [False], 0.1: [False]})
    r = mc.run_curriculum(easy, mc.CurriculumConfig(**TINY, backtrack=2))
    # 0.05 fails once: box 0 is redone, then 0.05 passes; 0.10 fails once: 0.05 is redone, then 0.10.
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.0, 0.05, 0.1, 0.05, 0.1])
    assert [s.success for s in r.stages] == [True, False, True, True, False, True, True]
    assert [s.redo_of for s in r.stages] == [None, None, 0, None, None, 3, None]
    assert [s.planned for s in r.stages] == [0, 1, 0, 1, 2, 1, 2]
    assert r.solved and r.failed_stage is None
    for redo, of in ((r.stages[2], r.stages[0]), (r.stages[5], r.stages[3])):
        # From the redone stage's own start, to a best that is one of its members, not that start.
        np.testing.assert_array_equal(redo.initial_knots, of.initial_knots)
        assert not np.array_equal(redo.best_knots, redo.initial_knots)
        assert redo.retime is None and redo.generations == TINY["generations"]
    # The retry starts from the redo's jump.
    np.testing.assert_array_equal(r.stages[3].initial_knots, r.stages[2].best_knots)
    np.testing.assert_array_equal(r.stages[6].initial_knots, r.stages[5].best_knots)
    assert "redone from an earlier start after a backtrack: stage 2 (stage 0's box), 5 (stage 3's box)" in (
        report.summary_table(r)
    )
    _validate_metrics(easy, r)
    # One backtrack is spent at 0.05 m; the failure at 0.10 m then ends the run.
    reset({0.05: [False], 0.1: [False]})
    one = mc.run_curriculum(easy, mc.CurriculumConfig(**TINY, backtrack=1))
    assert [s.success for s in one.stages] == [True, False, True, True, False] and one.failed_stage == 4
    # Off (the default), the first failure ends it, as before.
    reset({0.05: [False], 0.1: [False]})
    off = mc.run_curriculum(easy, mc.CurriculumConfig(**TINY))
    assert [s.success for s in off.stages] == [True, False] and off.failed_stage == 1


def test_backtrack_goes_behind_stages_solved_by_their_start(tries_limited):
    easy, reset = tries_limited
    # With looks, 0.05 and 0.10 m are solved by their warm start before any generation; 0.15 m fails.
    reset({0.0: [False], 0.15: [False, False]})
    config = mc.CurriculumConfig(
        **dict(TINY, heights=(0.0, 0.05, 0.1, 0.15)), stop_when_solved=True, backtrack=1
    )
    r = mc.run_curriculum(easy, config)
    assert [s.env["box_height"] for s in r.stages] == pytest.approx(
        [0.0, 0.05, 0.1, 0.15, 0.0, 0.05, 0.1, 0.15]
    )
    assert [s.generations for s in r.stages] == [3, 0, 0, 3, 3, 0, 0, 0]
    assert [s.redo_of for s in r.stages] == [None, None, None, None, 0, None, None, None]
    assert r.solved
    # The last jump a search found was stage 0's: redone from its start, then every box since.
    np.testing.assert_array_equal(r.stages[4].initial_knots, r.stages[0].initial_knots)
    np.testing.assert_array_equal(r.stages[5].initial_knots, r.stages[4].best_knots)


def test_a_failed_redo_is_redone(tries_limited):
    easy, reset = tries_limited
    config = mc.CurriculumConfig(**dict(TINY, heights=(0.0, 0.05)), backtrack=2)
    # Box 0 passes, fails its redo, passes the redo's redo; 0.05 m passes its retry after that.
    reset({0.0: [True, False], 0.05: [False]})
    r = mc.run_curriculum(easy, config)
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.0, 0.0, 0.05])
    assert [s.success for s in r.stages] == [True, False, False, True, True]
    assert [s.redo_of for s in r.stages] == [None, None, 0, 0, None]
    assert r.solved
    # Both redos from stage 0's start, with keys of their own.
    np.testing.assert_array_equal(r.stages[3].initial_knots, r.stages[0].initial_knots)
    assert not np.array_equal(r.stages[3].best_knots, r.stages[2].best_knots)
    # A first stage that fails has no solved box to go back to.
    reset({0.0: [False]})
    first = mc.run_curriculum(easy, config)
    assert len(first.stages) == 1 and first.failed_stage == 0


def test_a_failed_redo_goes_one_jump_further_back(tries_limited):
    easy, reset = tries_limited
    # 0.10 m fails; the redo of 0.05 m from its start fails too: box 0, whose jump 0.05 m started
    # from, is redone, then 0.05 m from the new jump, then 0.10 m is retried (next already).
    reset({0.05: [True, False], 0.1: [False]})
    r = mc.run_curriculum(easy, mc.CurriculumConfig(**TINY, backtrack=2))
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.1, 0.05, 0.0, 0.05, 0.1])
    assert [s.redo_of for s in r.stages] == [None, None, None, 1, 0, None, None]
    assert [s.success for s in r.stages] == [True, True, False, False, True, True, True]
    assert r.solved
    np.testing.assert_array_equal(r.stages[3].initial_knots, r.stages[1].initial_knots)
    np.testing.assert_array_equal(r.stages[4].initial_knots, r.stages[0].initial_knots)
    np.testing.assert_array_equal(r.stages[5].initial_knots, r.stages[4].best_knots)
    np.testing.assert_array_equal(r.stages[6].initial_knots, r.stages[5].best_knots)
    # The line of starts the driver followed, as the backtrack reads it.
    assert [cur._started_from(r.stages, i) for i in range(7)] == [None, 0, 1, 0, None, 4, 5]


def test_a_failed_redo_is_not_split(tries_limited):
    easy, reset = tries_limited
    # 0.02 and 0.10 m are solved by their start; 0.12 m fails, and a 10 mm half-step is under the
    # splits' floor: a backtrack redoes box 0. That redo fails; the last solved box (0.10 m) is
    # taller than box 0, and a split between the two would start from the 0.10 m jump: not made.
    reset({0.0: [False, True, False], 0.12: [False, False]})
    config = mc.CurriculumConfig(
        **dict(TINY, heights=(0.0, 0.02, 0.1, 0.12)),
        stop_when_solved=True,
        split_failed=3,
        split_min_step=0.03,
        backtrack=2,
    )
    r = mc.run_curriculum(easy, config)
    assert [s.env["box_height"] for s in r.stages] == pytest.approx(
        [0.0, 0.02, 0.1, 0.12, 0.0, 0.0, 0.02, 0.1, 0.12]
    )
    assert [s.redo_of for s in r.stages] == [None, None, None, None, 0, 0, None, None, None]
    assert [s.success for s in r.stages] == [True, True, True, False, False, True, True, True, True]
    assert r.solved


def test_backtrack_gives_the_baseline_the_larger_budget(tiny_task):
    config = mc.CurriculumConfig(**TINY, split_failed=2, backtrack=1)
    # (M + S) stages, and M + S + 1 more for the backtrack: the most a backtrack may insert.
    assert config.baseline_generations(tiny_task) == 3 * ((3 + 2) + (3 + 2 + 1))
    assert mc.CurriculumConfig(**TINY).baseline_generations(tiny_task) == 3 * 3


def test_a_finished_run_resumed_with_backtracks_goes_on(tries_limited, tmp_path):
    easy, reset = tries_limited
    config = mc.CurriculumConfig(**dict(TINY, checkpoint_every=1))
    more = dataclasses.replace(config, backtrack=2)
    reset({0.05: [False], 0.1: [False]})
    reference = mc.run_curriculum(easy, more)
    reset({0.05: [False], 0.1: [False]})
    ended = mc.run_curriculum(easy, config, checkpoint_dir=tmp_path / "c")
    assert ended.failed_stage == 1 and len(ended.stages) == 2

    def ask(p):
        if (p.stage, p.generation) == (2, 2):  # inside the redo of box 0
            mc.request_stop()

    # The same folder with two backtracks goes on from its failure; stopped inside the redo, the
    # status says what it redoes, and its best so far is a member's, not the start's.
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(easy, more, checkpoint_dir=tmp_path / "c", progress=ask)
    _, progress = mc.checkpoint.read_progress(tmp_path / "c")
    lines = _run_lines("curriculum", progress, 3)
    assert "now stage 2 box 0 m (a redo of stage 0's box): generation 2 of 3" in lines[-2], lines
    assert f"best so far {max(progress['best']):.3f}" in lines[-2]
    stopped = mc.stopped_result(easy, more, tmp_path / "c")
    assert stopped.stopped["redo_of"] == 0 and stopped.stopped["best_utility"] == pytest.approx(
        max(progress["best"])
    )
    # Resumed, it ends as one run with the backtracks from the start would have.
    resumed = mc.run_curriculum(easy, more, checkpoint_dir=tmp_path / "c")
    assert [s.env for s in resumed.stages] == [s.env for s in reference.stages]
    assert [s.redo_of for s in resumed.stages] == [s.redo_of for s in reference.stages]
    for a, b in zip(resumed.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)
    assert resumed.solved
    # Resumed again with the same backtracks, the finished run has nothing more to do.
    again = mc.run_curriculum(easy, more, checkpoint_dir=tmp_path / "c")
    assert len(again.stages) == len(resumed.stages)


class _PolishLimited(_StepLimited):
    """:class:`_StepLimited` whose step may be ``BOOST`` times taller from a box whose jump a polish
    (``CurriculumConfig.polish_failed``) has run at: a polish alone, or a polish and a split, carry it."""

    BOOST = 2.0
    polished: ClassVar[set] = set()

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        evaluate, cls, run = self.evaluate, type(self), self.run

        def noted(knots, env):
            if run == "polish":
                cls.polished.add(round(float(env.box_height), 6))
            return evaluate(knots, env)

        self.evaluate = noted

    @classmethod
    def step_from(cls, height: float) -> float:
        return cls.STEP * (cls.BOOST if round(height, 6) in cls.polished else 1.0)


@pytest.fixture
def polish_limited(tiny_task, monkeypatch):
    easy = _always_succeeds(tiny_task)
    monkeypatch.setattr(search_lib, "Search", _PolishLimited)

    def reset(boost=2.0):
        _PolishLimited.tallest = 0.0
        _PolishLimited.polished = set()
        _PolishLimited.BOOST = boost

    reset()
    return easy, reset


# A polish the size of a test: 2 generations of 4 members, 2 perturbed episodes and the gate's one.
TINY_POLISH = mc.PolishConfig(limit=2, generations=2, population=4, episodes=2)


def test_polish_failed_polishes_the_solved_best_and_retries_from_it(polish_limited):
    easy, reset = polish_limited
    config = mc.CurriculumConfig(**dict(TINY, generations=2), polish_failed=TINY_POLISH)
    r = mc.run_curriculum(easy, config)
    # 0.05 fails from 0, its retry from the polished 0 m jump succeeds; likewise 0.10 from 0.05.
    assert [s.env["box_height"] for s in r.stages] == pytest.approx([0.0, 0.05, 0.05, 0.1, 0.1])
    assert [s.success for s in r.stages] == [True, False, True, False, True]
    assert [s.planned for s in r.stages] == [0, 1, 1, 2, 2]
    assert r.solved and r.failed_stage is None
    assert [(p["stage"], p["failed_stage"]) for p in r.polishes] == [(0, 1), (2, 3)]
    assert all(p["used"] and p["success"] and p["population"] == 4 for p in r.polishes)
    # Each retry starts from its polish's knots, which are the best of a one-stage gated robust run
    # at the solved box from the solved best: the polish's configuration, run on its own.
    for p, retry, solved in (
        (r.polishes[0], r.stages[2], r.stages[0]),
        (r.polishes[1], r.stages[4], r.stages[2]),
    ):
        np.testing.assert_array_equal(retry.initial_knots, np.asarray(p["knots"], np.float32))
        alone = dataclasses.replace(
            mc.polish.polish_run_config(config, TINY_POLISH), heights=(solved.env["box_height"],)
        )
        reset()
        own = mc.run_curriculum(easy, alone, initial_knots=solved.best_knots).stages[0]
        np.testing.assert_array_equal(own.best_knots, np.asarray(p["knots"], np.float32))
        assert p["changed"] == (not np.array_equal(own.best_knots, solved.best_knots))
        assert p["utility_after"] == pytest.approx(own.best_utility)
    steps = easy.num_steps * easy.n_substeps
    assert all(p["env_steps"] == 2 * 4 * 3 * steps for p in r.polishes)
    assert r.env_steps == 5 * 2 * 8 * steps + 2 * (2 * 4 * 3 * steps)
    table = report.summary_table(r)
    assert "stage 0 (0 m) polished after stage 1 failed" in table and "the retry started from it" in table
    out = r.arrays()
    np.testing.assert_array_equal(out["polish1_knots"], np.asarray(r.polishes[1]["knots"], np.float32))
    summary = r.summary()
    assert "knots" not in summary["polishes"][0]
    jsonschema.validate(
        {"schema_version": 1, "task": easy.name, "device": "cpu", "curriculum": summary, "baseline": None},
        report.METRICS_SCHEMA,
    )


def test_polish_failed_then_a_split_starts_from_the_polished_jump(polish_limited):
    easy, reset = polish_limited
    reset(boost=1.5)  # a polished 0.03 m step grows to 0.045 m: short of the 0.05 m steps
    config = mc.CurriculumConfig(**dict(TINY, generations=2), polish_failed=TINY_POLISH, split_failed=3)
    seen = []
    r = mc.run_curriculum(easy, config, progress=seen.append)
    heights = [0.0, 0.05, 0.05, 0.025, 0.05, 0.1, 0.1, 0.075, 0.1]
    assert [s.env["box_height"] for s in r.stages] == pytest.approx(heights)
    assert [s.success for s in r.stages] == [True, False, False, True, True, False, False, True, True]
    assert [s.planned for s in r.stages] == [0, 1, 1, None, 1, 2, 2, None, 2]
    # A stage is polished once: the retry's failure splits, and the split starts from the polished jump.
    assert [(p["stage"], p["failed_stage"]) for p in r.polishes] == [(0, 1), (4, 5)]
    # Each polish reports its generations under the stage it polishes.
    polish_reports = [(p.stage, p.generation) for p in seen if p.run == "polish"]
    assert polish_reports == [(0, 1), (0, 2), (4, 1), (4, 2)]
    np.testing.assert_array_equal(r.stages[3].initial_knots, np.asarray(r.polishes[0]["knots"], np.float32))
    np.testing.assert_array_equal(r.stages[7].initial_knots, np.asarray(r.polishes[1]["knots"], np.float32))
    assert r.solved
    # The limit: one polish, then the 0.10 m failure is split from the unpolished 0.05 m jump.
    reset(boost=2.0)
    one = mc.run_curriculum(
        easy, dataclasses.replace(config, polish_failed=dataclasses.replace(TINY_POLISH, limit=1))
    )
    assert [s.env["box_height"] for s in one.stages] == pytest.approx([0.0, 0.05, 0.05, 0.1, 0.075, 0.1])
    assert len(one.polishes) == 1 and one.solved
    np.testing.assert_array_equal(one.stages[4].initial_knots, one.stages[2].best_knots)


def test_polish_failed_compiles_its_program_once(polish_limited, count_compiles):
    easy, reset = polish_limited
    config = mc.CurriculumConfig(**dict(TINY, generations=2), polish_failed=TINY_POLISH)
    with count_compiles() as one:  # one polish, then the run ends at the 0.10 m failure
        r1 = mc.run_curriculum(
            easy, dataclasses.replace(config, polish_failed=dataclasses.replace(TINY_POLISH, limit=1))
        )
    reset()
    with count_compiles() as two:
        r2 = mc.run_curriculum(easy, config)
    assert (len(r1.polishes), len(r2.polishes)) == (1, 2)
    assert one.count > 0 and two.count == one.count


def test_polish_failed_gives_the_baseline_the_larger_budget(tiny_task):
    config = mc.CurriculumConfig(**dict(TINY, generations=2), polish_failed=TINY_POLISH, split_failed=1)
    # (3 stages + 1 split + 2 retries) x 2, and per polish 2 x 4 x 3 rollouts = 3 generations of 8.
    assert config.baseline_generations(tiny_task) == 2 * (3 + 1 + 2) + 2 * 3
    assert mc.run_baseline(tiny_task, config).stages[0].generations == 2 * (3 + 1 + 2) + 2 * 3


def test_polish_failed_survives_a_stop_inside_the_polish(polish_limited, tmp_path):
    easy, reset = polish_limited
    config = mc.CurriculumConfig(**dict(TINY, generations=2, checkpoint_every=1), polish_failed=TINY_POLISH)
    reference = mc.run_curriculum(easy, config)

    def ask(p):
        if p.run == "polish" and p.generation == 1:  # the first polish's first generation
            mc.request_stop()

    reset()
    folder = tmp_path / "checkpoints" / "curriculum"
    with pytest.raises(KeyboardInterrupt):
        mc.run_curriculum(easy, config, checkpoint_dir=folder, progress=ask)
    assert (tmp_path / "checkpoints" / "curriculum_polish0").is_dir()  # the polish's own checkpoints
    # What the stop leaves: stages 0 and 1 finished, the polish in flight, the retry next.
    part = mc.stopped_result(easy, config, folder)
    assert [s.index for s in part.stages] == [0, 1] and part.polishes == []
    assert part.stopped["stage"] == 2 and part.stopped["polishing"] == {"stage": 0, "failed_stage": 1}
    assert "stopped inside the polish of stage 0's best" in report.summary_table(part)
    progress = mc.checkpoint.read_progress(folder)[1]
    polish = mc.checkpoint.read_progress(tmp_path / "checkpoints" / "curriculum_polish0")[1]
    lines = _run_lines("curriculum", progress, 2, polish)
    assert lines[-1].startswith("  now polishing stage 0's best (box 0 m): generation 1;"), lines
    summary = part.summary()
    jsonschema.validate(
        {"schema_version": 1, "task": easy.name, "device": "cpu", "curriculum": summary, "baseline": None},
        report.METRICS_SCHEMA,
    )
    result = mc.run_curriculum(easy, config, checkpoint_dir=folder)
    assert [s.env for s in result.stages] == [s.env for s in reference.stages]
    for a, b in zip(result.stages, reference.stages, strict=True):
        np.testing.assert_array_equal(a.best_knots, b.best_knots)
    for a, b in zip(result.polishes, reference.polishes, strict=True):
        np.testing.assert_array_equal(np.asarray(a["knots"]), np.asarray(b["knots"]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"limit": 0}, "polish limit"),
        ({"generations": 1.5}, "polish generations"),
        ({"episodes": 0}, "polish episodes"),
        ({"population": 1}, "polish population"),
        ({"sigma": 0.0}, "polish sigma"),
        ({"sigma_max": 0.001}, "polish sigma_max"),
        ({"height_noise": 0.0}, "polish height_noise"),
    ],
)
def test_polish_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mc.PolishConfig(**kwargs)


def test_polish_failed_config_is_checked_and_round_trips():
    with pytest.raises(ValueError, match="polish_failed must be a PolishConfig"):
        mc.CurriculumConfig(polish_failed=2)
    with pytest.raises(ValueError, match="polish_failed: sigma_max is supported by CMA_ES"):
        mc.CurriculumConfig(strategy="SNES", polish_failed=mc.PolishConfig())
    config = mc.CurriculumConfig(**TINY, polish_failed=mc.PolishConfig(limit=3, generations=5))
    back = mc.CurriculumConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config and back.polish_failed.generations == 5


def _alone_scored_lower(by: float):
    """A ``Search`` whose evaluation of one set of knots alone scores them ``by`` lower than the
    search's batch does, but for the stage's start: a batch outlier that no look repeats (as a
    chaotic jump's can be on MJX in float32)."""

    class Outlier(search_lib.Search):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            starts, evaluate = {}, self.evaluate

            def alone(knots, env):
                m = evaluate(knots, env)
                k = np.asarray(knots)
                start = starts.setdefault(float(env.box_height), k[0].tobytes()) == k[0].tobytes()
                if len(k) > 1 or start:
                    return m
                return m._replace(utility=np.asarray(m.utility) - np.float32(by))

            self.evaluate = alone

    return Outlier


def test_a_best_that_a_look_scores_lower_keeps_the_lower_score(
    tiny_task, monkeypatch, compiled_names, tmp_path
):
    # Each look (after generations 2 and 4) scores a best other than the stage's start 1000 lower
    # alone than the batch did: the best takes that score, so the next generation's best member
    # replaces it. Replayed from the per-generation bests, the stage ends holding what that rule
    # predicts, and rescoring compiles nothing new.
    config = mc.CurriculumConfig(
        **dict(TINY, heights=(0.0, 0.05), generations=6, checkpoint_every=2, population=9),
        stop_when_solved=True,
        continue_on_failure=True,
    )
    fitness = mc.make_fitness(tiny_task, 20, "native")
    plain = mc.run_curriculum(tiny_task, config)
    assert compiled_names().count("jit(_advance)") == 1
    assert [s.rescores for s in plain.stages] == [0, 0]  # the native backend repeats its scores
    for p in plain.stages:  # without rescoring: the best of every generation and of the start
        best_ever = max(float(np.max(p.best_per_generation)), p.initial_utility)
        assert float(fitness(p.best_knots[None], p.env["box_height"])[0]) == pytest.approx(
            best_ever, abs=1e-4
        )
    monkeypatch.setattr(search_lib, "Search", _alone_scored_lower(1000.0))
    result = mc.run_curriculum(tiny_task, config)
    assert [s.generations for s in result.stages] == [6, 6] and not result.solved
    for s in result.stages:
        recorded, is_start, lowered, rescores = s.initial_utility, True, False, 0
        for g, best in enumerate(s.best_per_generation.tolist(), start=1):
            if best > recorded:
                recorded, is_start, lowered = best, False, False
            if g in (2, 4) and not is_start and not lowered:
                recorded, lowered, rescores = recorded - 1000.0, True, rescores + 1
        assert s.rescores == rescores and rescores >= 1
        batch = float(fitness(s.best_knots[None], s.env["box_height"])[0])
        assert batch == pytest.approx(recorded + (1000.0 if lowered else 0.0), abs=1e-3)
        assert s.best_utility == pytest.approx(batch - (0.0 if is_start else 1000.0), abs=1e-3)
    assert compiled_names().count("jit(_advance)") == 2  # one a run: rescored carries reuse it
    metrics = json.loads(report.write_metrics(tmp_path, tiny_task.name, "cpu", result, None).read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert [s["rescores"] for s in metrics["curriculum"]["stages"]] == [s.rescores for s in result.stages]


def _replayed_as(agrees: bool):
    """A native ``Search`` with a C replay gate (which the native backend, being that replay, never
    builds): the real native metrics, or with ``agrees=False`` the same metrics with every member
    failing, as a jump that succeeds only in float32 MJX does in C MuJoCo."""

    class Replayed(search_lib.Search):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            assert self.replay is None  # the native backend: nothing to replay
            real = self.evaluate
            self.replay = (
                real if agrees else (lambda k, e: real(k, e)._replace(success=np.zeros(len(k), bool)))
            )

    return Replayed


def test_replay_gate_decides_success(tiny_task, monkeypatch, tmp_path):
    # Every state passes the success test: ungated, every stage is solved at its first look. A
    # replay that agrees changes nothing; one that refuses every jump fails every stage, which then
    # runs all its generations and counts each refused success.
    easy = _always_succeeds(tiny_task)
    config = mc.CurriculumConfig(
        **dict(TINY, heights=(0.0, 0.05), generations=4, checkpoint_every=2),
        stop_when_solved=True,
        continue_on_failure=True,
        replay_gate=True,
    )
    plain = mc.run_curriculum(easy, dataclasses.replace(config, replay_gate=False))
    assert plain.solved and [s.generations for s in plain.stages] == [0, 0]
    agreeing, refusing = _replayed_as(True), _replayed_as(False)
    monkeypatch.setattr(search_lib, "Search", agreeing)
    agreed = mc.run_curriculum(easy, config)
    assert [(s.success, s.generations, s.replay_refusals) for s in agreed.stages] == [(True, 0, 0)] * 2
    np.testing.assert_array_equal(agreed.stages[-1].best_knots, plain.stages[-1].best_knots)
    monkeypatch.setattr(search_lib, "Search", refusing)
    refused = mc.run_curriculum(easy, config)
    assert not any(s.success for s in refused.stages)
    # Looks before generations 0 and 2 and the stage's end: three refusals a stage.
    assert [(s.generations, s.replay_refusals) for s in refused.stages] == [(4, 3), (4, 3)]
    baseline = mc.run_baseline(easy, dataclasses.replace(config, heights=(0.05,)))
    assert not baseline.solved and baseline.stages[0].replay_refusals == 3
    metrics = json.loads(report.write_metrics(tmp_path, easy.name, "cpu", refused, baseline).read_text())
    jsonschema.validate(metrics, report.METRICS_SCHEMA)
    assert [s["replay_refusals"] for s in metrics["curriculum"]["stages"]] == [3, 3]


def test_replay_gate_on_mjx_replays_in_c(tiny_task):
    # On MJX the gate is a native replay of the run's own utility and success test: a calm jump that
    # both backends accept passes it, and a batch that MJX fails whole is not replayed.
    config = mc.CurriculumConfig(**dict(TINY, backend="mjx"), replay_gate=True)
    easy = _always_succeeds(tiny_task)
    gated = search_lib.Search(easy, config, mc.make_fitness(easy, 20, "mjx"), "curriculum", 3)
    assert gated.replay is not None
    home = jnp.zeros((2, 20, easy.action_dim), jnp.float32)
    env = mc.EnvParams(box_height=0.05)
    m = gated.judge(home, env)
    assert np.asarray(m.success).tolist() == [True, True] and gated.replay_refusals == 0
    gated.replay = lambda k, e: pytest.fail("a failure on MJX was replayed")
    assert not np.asarray(gated.judge(jnp.full_like(home, jnp.nan), env).success).any()  # no valid knots
    native = dataclasses.replace(config, backend="native")
    assert (
        search_lib.Search(easy, native, mc.make_fitness(easy, 20, "native"), "curriculum", 3).replay is None
    )
    with pytest.raises(ValueError, match="replay_gate must be a bool"):
        mc.CurriculumConfig(replay_gate=1)
    assert mc.CurriculumConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    # A replay at another solver cap than the search's gates a native run too, at that cap.
    capped = search_lib.Search(
        easy,
        dataclasses.replace(native, replay_iterations=20),
        mc.make_fitness(easy, 20, "native"),
        "curriculum",
        3,
    )
    assert capped.replay is not None
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="replay_iterations must be None or an integer >= 1"):
            mc.CurriculumConfig(replay_iterations=bad)
