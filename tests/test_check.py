"""The check of a found jump: replay in C MuJoCo and perturbed episodes; the torso-mass perturbation."""

import dataclasses
import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jsonschema
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import curriculum as cur
from mjx_curriculum import report
from mjx_curriculum import tasks as tasks_lib

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"

# An open-loop jump is chaotic: controls that differ in their last float32 bit between CPUs (XLA's
# vector code follows the instruction set) can end a borderline jump elsewhere. Replayed on an AMD
# Zen 1 (family 23), the recorded successes' utilities agree to 1e-7 to 4e-6 relative, yet one stage
# best in each of four from-flat runs (seed 3 and 5 at 0.05 m, seed 4 at 0.25 m, seed 6 at 0.20 m)
# and one box of a height sweep end elsewhere. On an AMD Zen 3 (family 25) two of the 13 stage bests
# of seed 7's backtracks flip: a 0.225 m success, and the last 0.2375 m failure, which ended 0.08 m
# from the goal at 0.514 m/s against the settle test's 0.5. So a record's outcomes must match in all
# places but one, and one more for each 12 outcomes (_flips_allowed): a change to the physics or the
# scoring moves many of them, and the successes' utilities with them.
FLIPS_ALLOWED = 1


def _flips_allowed(count: int) -> int:
    """How many of ``count`` recorded outcomes may flip on another CPU (``FLIPS_ALLOWED``)."""
    return FLIPS_ALLOWED + count // 12


# The recorded runs in benchmarks/results ran C MuJoCo at the scene's 4 Newton iterations, before the
# converged cap (mc.NATIVE_ITERATIONS) became the native default: their records are reproduced on
# that physics. What the converged solver makes of their jumps is pinned apart
# (test_c_mujoco_at_the_scenes_iterations_is_unconverged_on_the_box).
AS_RECORDED = mc.FitnessOptions(native_iterations=None)


@pytest.fixture(scope="module")
def knots():
    # Large enough that the actuators saturate: force limits and mass then change the motion.
    return np.asarray(jax.random.normal(jax.random.PRNGKey(5), (20, 6)) * 1.5, np.float32)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(episodes=-1), "episodes"),
        (dict(episodes=2.5), "episodes"),
        (dict(height_noise=-0.1), "height_noise"),
        (dict(friction_noise=1.0), "friction_noise"),
        (dict(mass_noise=float("nan")), "mass_noise"),
        (dict(episodes=0, replay=False), "checks nothing"),
        (dict(seed=1.5), "seed"),
    ],
)
def test_bad_check_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mc.CheckConfig(**kwargs)


def test_noiseless_check_is_the_nominal_fitness(short_cheetah, knots):
    config = mc.CheckConfig(episodes=2, height_noise=0.0, friction_noise=0.0, force_noise=0.0, mass_noise=0.0)
    options = mc.FitnessOptions(settle_weight=5.0)
    check = mc.make_check(short_cheetah, 20, "mjx", options, config)
    out = check(knots, mc.EnvParams(box_height=0.1), 0)
    native = mc.make_fitness(short_cheetah, 20, "native", options=options)
    mjx = mc.make_fitness(short_cheetah, 20, "mjx", options=options)
    # The replay is the C rollout; the perturbed episodes are on the run's backend (MJX here).
    assert out["replay"]["utility"] == pytest.approx(float(native(knots[None], 0.1)[0]), abs=1e-6)
    expected = float(mjx(knots[None], 0.1)[0])
    assert out["perturbed"]["mean_utility"] == pytest.approx(expected, rel=1e-5)
    assert out["perturbed"]["min_utility"] == pytest.approx(expected, rel=1e-5)
    assert out["perturbed"]["episodes"] == 2 and out["time_s"] >= 0


def test_check_draws_are_fixed_by_its_seed_and_stage(short_cheetah, knots):
    config = mc.CheckConfig(episodes=4, height_noise=0.03, force_noise=0.3, mass_noise=0.3)
    check = mc.make_check(short_cheetah, 20, "native", mc.FitnessOptions(), config)
    a = check(knots, mc.EnvParams(box_height=0.1), 3)
    b = check(knots, mc.EnvParams(box_height=0.1), 3)
    c = check(knots, mc.EnvParams(box_height=0.1), 4)
    a.pop("time_s"), b.pop("time_s"), c.pop("time_s")
    assert a == b
    assert a["perturbed"]["mean_utility"] != c["perturbed"]["mean_utility"]
    keys = [mc.CheckConfig(seed=s).key(0) for s in (0, 1)]
    assert not np.array_equal(keys[0], keys[1])


def test_mass_scale_moves_the_torso_mass_on_both_backends(short_laikago, knots):
    env = mc.EnvParams(mass_scale=1.3)
    model = tasks_lib.with_env(short_laikago.mjx_model, env, short_laikago)
    torso = short_laikago._ids["torso_body"]
    base = short_laikago.mj_model.body_mass[torso]
    assert float(model.body_mass[torso]) == pytest.approx(1.3 * base, rel=1e-6)
    others = np.delete(np.asarray(model.body_mass), torso)
    np.testing.assert_allclose(others, np.delete(short_laikago.mj_model.body_mass, torso), rtol=1e-6)
    with pytest.raises(ValueError, match="mass_scale"):
        short_laikago.check_env(mc.EnvParams(mass_scale=0.0))
    # A heavier torso changes the motion, and the two backends agree on how (0.4 s, calm start).
    calm = jnp.asarray(knots[None] * 0.2)
    for backend in ("native", "mjx"):
        f = jax.jit(mc.make_fitness(short_laikago, 20, backend).metrics)
        light, heavy = f(calm, mc.EnvParams()), f(calm, env)
        assert float(heavy.final_position[0, 2]) < float(light.final_position[0, 2]) - 1e-3, backend
        if backend == "native":
            ref = heavy
    np.testing.assert_allclose(heavy.final_position, ref.final_position, atol=5e-3)


def test_mass_noise_draws_around_the_nominal_mass(short_cheetah):
    options = mc.FitnessOptions(episodes=8, mass_noise=0.2)
    envs = mc.robust.episode_envs(jax.random.PRNGKey(0), mc.EnvParams(mass_scale=1.1), options, 0.6)
    scale = np.asarray(envs.mass_scale)
    assert np.all(np.abs(scale - 1.1) <= 1.1 * 0.2 + 1e-6) and np.ptp(scale) > 0
    # Adding the mass draw left the older perturbations' draws as they were.
    older = dataclasses.replace(options, mass_noise=0.0, force_noise=0.3)
    with_mass = dataclasses.replace(options, force_noise=0.3)
    a = mc.robust.episode_envs(jax.random.PRNGKey(0), mc.EnvParams(), older, 0.6)
    b = mc.robust.episode_envs(jax.random.PRNGKey(0), mc.EnvParams(), with_mass, 0.6)
    np.testing.assert_array_equal(a.force_scale, b.force_scale)
    assert not mc.robust.is_nominal(mc.FitnessOptions(mass_noise=0.1))


def test_curriculum_checks_each_stage_and_resumes_with_another_check(short_cheetah, tmp_path):
    config = mc.CurriculumConfig(
        heights=(0.0, 0.1),
        generations=2,
        population=6,
        backend="native",
        seed=2,
        continue_on_failure=True,
        check=mc.CheckConfig(episodes=3),
    )
    r = mc.run_curriculum(short_cheetah, config, checkpoint_dir=tmp_path / "ck")
    for s in r.stages:
        # Native run: the C replay repeats the stage's own evaluation exactly.
        assert s.check["replay"]["utility"] == s.best_utility
        assert s.check["replay"]["success"] == s.success
        assert 0.0 <= s.check["perturbed"]["success_rate"] <= 1.0
    path = report.write_metrics(tmp_path, short_cheetah.name, "cpu", r, None)
    jsonschema.validate(json.loads(path.read_text()), report.METRICS_SCHEMA)
    table = report.summary_table(r)
    assert "replay" in table and "perturbed %" in table
    # The check is not part of the fingerprint: the finished run resumes under another check.
    other = dataclasses.replace(config, check=mc.CheckConfig(episodes=0))
    again = mc.run_curriculum(short_cheetah, other, checkpoint_dir=tmp_path / "ck")
    assert [s.best_utility for s in again.stages] == [s.best_utility for s in r.stages]
    # Off by default.
    assert mc.CurriculumConfig().check is None
    assert mc.CurriculumConfig.from_dict(config.to_dict()) == config


def test_check_of_diverging_knots_is_reported_not_raised(short_cheetah):
    config = mc.CheckConfig(episodes=2)
    check = mc.make_check(short_cheetah, 20, "native", mc.FitnessOptions(), config)
    out = check(np.full((20, 6), np.nan, np.float32), mc.EnvParams(box_height=0.1), 0)
    assert out["replay"]["diverged"] and not out["replay"]["success"]
    assert out["perturbed"]["diverged"] == 2 and out["perturbed"]["success_rate"] == 0.0
    jsonschema.validate(report.json_safe(out), report._STAGE["properties"]["check"])


def test_curriculum_and_baseline_share_one_compiled_check(short_cheetah, compiled_names):
    config = mc.CurriculumConfig(
        heights=(0.0, 0.1),
        generations=1,
        population=4,
        backend="native",
        seed=7,
        continue_on_failure=True,
        check=mc.CheckConfig(episodes=2, seed=7),  # a config no other test uses: a fresh cache entry
    )
    mc.run_curriculum(short_cheetah, config)
    mc.run_baseline(short_cheetah, config)
    names = compiled_names()
    assert names.count("jit(episode_metrics)") == 1, names


def test_scored_controls_replay_exactly_in_c_mujoco(native_fitness, short_laikago):
    fitness, metrics = native_fitness
    knots = np.array(0.3 * jax.random.normal(jax.random.PRNGKey(7), (3, 20, 6)), np.float32)
    knots[2, 4, 1] = np.nan  # a diverged member holds the home pose
    m = metrics(knots, 0.1)
    assert m.controls.shape == (3, short_laikago.num_steps, short_laikago.mj_model.nu)
    for i in range(2):
        qpos = mc.check.replay_controls(short_laikago, np.asarray(m.controls[i]), 0.1)
        assert qpos.shape == m.trajectory.shape[1:] and qpos.dtype == np.float64
        np.testing.assert_array_equal(qpos.astype(np.float32), np.asarray(m.trajectory[i]))
    home = np.broadcast_to(np.float32(short_laikago.home_ctrl), m.controls.shape[1:])
    np.testing.assert_array_equal(np.asarray(m.controls[2]), home)
    assert fitness.metrics(knots[:1], 0.1).controls is None  # only with the trajectory


def test_a_found_vault_replays_exactly_over_the_whole_episode(laikago):
    # A 0.40 m jump found by the native backend (docs/RESULTS.md): over 4 s of contacts a box
    # 6e-9 m off (0.40 in float64 against float32) already ends elsewhere, so the replay must
    # see the environment exactly as the fitness did.
    path = RESULTS / "laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz"
    with np.load(path) as z:
        knots = z["curriculum_stage0_best_knots"][None].astype(np.float32)
    fitness = mc.make_fitness(laikago, 20, "native", options=AS_RECORDED)
    m = jax.jit(lambda k: fitness.metrics(k, 0.40, trajectory=True, stride=20))(knots)
    assert bool(m.success[0])
    qpos = mc.check.replay_controls(laikago, np.asarray(m.controls[0]), 0.40, iterations=None)
    np.testing.assert_array_equal(qpos[::20].astype(np.float32), np.asarray(m.trajectory[0]))
    assert bool(laikago.trajectory_success(qpos))


@pytest.mark.parametrize(
    "controls, env, match",
    [
        (np.zeros((10, 11)), 0.1, r"shape \(steps, 12\)"),
        (np.zeros((2, 10, 12)), 0.1, r"shape \(steps, 12\)"),
        (np.full((10, 12), np.nan), 0.1, "finite"),
        (np.zeros((10, 12), np.int32), 0.1, "floating"),
        (np.zeros((10, 12)), -0.1, "box_height"),
    ],
)
def test_replay_controls_rejects_bad_input(short_laikago, controls, env, match):
    with pytest.raises(ValueError, match=match):
        mc.check.replay_controls(short_laikago, controls, env)
    for bad in (0, True, 2.5):
        with pytest.raises(ValueError, match="iterations must be None or an integer"):
            mc.check.replay_controls(short_laikago, np.zeros((10, 12)), 0.1, iterations=bad)


def _result_knots(name, key):
    with np.load(RESULTS / name) as z:
        return z[key].astype(np.float32)


def _result_json(name):
    return json.loads((RESULTS / name).read_text())


def test_height_sweep_finds_how_far_a_jump_reaches_in_box_height(laikago, count_compiles):
    # The one-run chain's 0.05 m jump (docs/RESULTS.md) still succeeds on lower boxes and 5 mm
    # higher; 10 mm higher its simulation diverges.
    knots = _result_knots(
        "laikago_h100host_native_256_restart_from_start_knots.npz", "curriculum_stage1_best_knots"
    )
    fitness = mc.make_fitness(laikago, 20, "native", options=AS_RECORDED)
    r = mc.height_sweep(fitness, knots, 0.05, [0.01, -0.01, -0.005, 0.0, 0.005])
    assert r["offsets_m"] == [-0.01, -0.005, 0.0, 0.005, 0.01]  # sorted
    np.testing.assert_allclose(r["heights_m"], [0.04, 0.045, 0.05, 0.055, 0.06])
    assert r["success"] == [True, True, True, True, False]
    assert r["band_m"] == [-0.01, 0.005]
    assert r["utility"][-1] < -1e9  # diverged: ranked last
    # Offset 0 is the plain evaluation of the knots on that box.
    assert r["utility"][2] == float(fitness.metrics(knots[None], 0.05).utility[0])
    # The found vault succeeds on its own 0.40 m box only: 5 mm either way it lands on the box.
    vault = _result_knots(
        "laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz", "curriculum_stage0_best_knots"
    )
    with count_compiles() as compiles:  # as many heights with the same fitness: compiled already
        r = mc.height_sweep(fitness, vault, 0.40, [-0.01, -0.005, 0.0, 0.005, 0.01])
    assert compiles.count == 0
    assert r["success"] == [False, False, True, False, False]
    assert r["band_m"] == [0.0, 0.0]
    assert min(r["body_contact_time_s"][:2] + r["body_contact_time_s"][3:]) > 1.0


def test_knot_sweep_counts_the_perturbed_knots_that_still_succeed(laikago, count_compiles):
    # Seed 5's 0.2375 m jump (docs/RESULTS.md): its own knots succeed; none of 8 draws at 0.1 rad do.
    _, fitness = _fast_preset_fitness(laikago)
    knots = _result_knots(
        "laikago_cpu_native_fast_preset_from_flat_seed5_knots.npz", "curriculum_stage10_best_knots"
    )
    key = jax.random.PRNGKey(0)
    r = mc.knot_sweep(key, fitness, knots, 0.2375, [0.0, 0.1], draws=8)
    assert r["sigmas"] == [0.0, 0.1] and r["draws"] == 8
    assert r["successes"] == [8, 0]
    plain = float(fitness.metrics(jnp.asarray(knots)[None], 0.2375).utility[0])
    assert r["median_utility"][0] == pytest.approx(plain, abs=1e-4) and r["best_utility"][1] < plain
    # The draws come from the key alone, the same for every scale: a scale given twice repeats itself;
    # the same call again compiles nothing.
    with count_compiles() as compiles:
        again = mc.knot_sweep(key, fitness, knots, 0.2375, [0.1, 0.0], draws=8)
    assert compiles.count == 0
    assert again["successes"] == [0, 8] and again["best_utility"][0] == r["best_utility"][1]
    other = mc.knot_sweep(jax.random.PRNGKey(1), fitness, knots, 0.2375, [0.0, 0.1], draws=8)
    assert other["best_utility"][1] != r["best_utility"][1]
    for kwargs, match in (
        (dict(sigmas=[-0.1]), "sigmas"),
        (dict(sigmas=[]), "sigmas"),
        (dict(draws=0), "draws"),
        (dict(height=0.9), "height"),
        (dict(knots=knots[:, :5]), "shape"),
        (dict(knots=np.full_like(knots, np.nan)), "finite"),
    ):
        call = dict(knots=knots, height=0.2375, sigmas=[0.1], draws=2) | kwargs
        with pytest.raises(ValueError, match=match):
            mc.knot_sweep(key, fitness, call["knots"], call["height"], call["sigmas"], call["draws"])


def test_the_knot_noise_bands_are_as_recorded(laikago):
    # benchmarks/results/knot_noise_laikago_fast_preset_runs_cpu.json (docs/RESULTS.md): seed 3's
    # 0.15 m jump keeps succeeding under knot noise, seed 5's 0.2375 m jump has no succeeding
    # neighbour even at 1 mrad. The draws do not depend on the scales asked for, so two suffice.
    # A noisy jump that ends at the edge of the success radius can go either way on another CPU
    # (the float rounding of the noise and of the physics differs between instruction sets), so
    # the counts may move by a few of the 128 draws; the bands themselves may not.
    _, fitness = _fast_preset_fitness(laikago)
    record = _result_json("knot_noise_laikago_fast_preset_runs_cpu.json")
    assert record["knot_noise"] == {"sigmas": [0.1, 0.03, 0.01, 0.003, 0.001], "draws": 128, "seed": 0}
    rows = {(r["run"].rsplit("/", 1)[-1], r["height_m"]): r for r in record["rows"]}
    cases = (
        ("laikago_native_fast_preset_from_flat_seed3", 0.15, 3),
        ("laikago_cpu_native_fast_preset_from_flat_seed5", 0.2375, 10),
    )
    for run, height, stage in cases:
        row = rows[(run, height)]
        assert row["stage"] == stage
        knots = _result_knots(f"{run}_knots.npz", f"curriculum_stage{stage}_best_knots")
        r = mc.knot_sweep(jax.random.PRNGKey(0), fitness, knots, height, [0.1, 0.001], draws=128)
        recorded = row["knot_noise"]["successes"]
        for got, want in zip(r["successes"], (recorded[0], recorded[4]), strict=True):
            assert abs(got - want) <= 3, (run, r["successes"], recorded)
    assert rows[cases[0][:2]]["knot_noise"]["successes"][4] == 125
    assert rows[cases[1][:2]]["knot_noise"]["successes"] == [0, 0, 0, 0, 0]


def _gated_polish_record(fitness, name, run, stage, height):
    """A gated polish's log and knots; its start is the from-flat ``run``'s ``stage`` best, and both
    the start and the polished jump give the recorded box sweep around ``height`` again."""
    log = _result_json(f"{name}_log.json")
    assert log["polish_config"]["fitness_options"]["robust_gate"]
    assert (log["polish_config"]["sigma"], log["polish_config"]["population"]) == (0.003, 64)
    with np.load(RESULTS / f"{name}_knots.npz") as z:
        knots = {k: z[k].astype(np.float32) for k in z.files}
    start = _result_knots(
        f"laikago_cpu_native_fast_preset_from_flat_{run}_knots.npz", f"curriculum_stage{stage}_best_knots"
    )
    np.testing.assert_array_equal(knots["start"], start)
    for key in ("start", "polished"):
        r = mc.height_sweep(fitness, knots[key], height, log[f"sweep_{key}"]["offsets_m"])
        _assert_outcomes_as_recorded(r["success"], log[f"sweep_{key}"]["success"], (name, key))
    return log, knots


def test_the_gated_polishes_are_as_recorded(laikago):
    # docs/RESULTS.md, "a gated robust polish": seed 5's 0.2375 m jump came back unchanged; seed 0's
    # 0.20 m jump came back a better jump on more of the taller boxes, and the 0.25 m stage from it
    # ended astride the box.
    _, fitness = _fast_preset_fitness(laikago)
    seed5 = _result_json("laikago_cpu_native_64x4_gated_polish_0.2375m_seed5_log.json")
    assert seed5["polish"]["unchanged"] and seed5["polish"]["success"] and seed5["next"] is None
    name = "laikago_cpu_native_64x4_gated_polish_0.20m_then_0.25m_seed0"
    log, knots = _gated_polish_record(fitness, name, "seed0", 4, 0.20)
    polished, next_best = knots["polished"], knots["next_best"]
    taller = [sum(log[k]["success"][11:]) for k in ("sweep_start", "sweep_polished")]
    assert taller == [2, 3]
    m = fitness.metrics(jnp.asarray(polished)[None], 0.20)
    assert bool(m.success[0]) and float(m.utility[0]) == pytest.approx(
        log["polish"]["best_utility"], abs=1e-4
    )
    after = fitness.metrics(jnp.asarray(next_best)[None], 0.25)
    assert not bool(after.success[0]) and log["next"]["success"] is False
    # A failed end is chaotic across CPUs (``FLIPS_ALLOWED``): where it ended, from the log.
    assert float(after.utility[0]) == pytest.approx(log["next"]["best_utility"], rel=0.01)
    assert 0.4 < log["next"]["goal_distance"] < 0.6  # astride the box (filmstrip)


def test_the_gated_polish_of_seed4s_jump_and_the_steps_after_it_are_as_recorded(laikago):
    # docs/RESULTS.md, "a gated polish, then smaller steps": seed 4's run stopped after its 0.275 m
    # jump; polished there, the jump succeeds on boxes up to 0.285 m (from 0.28 m), and from it the
    # 0.2875 m box is solved by the retimed start alone and the 0.30 m box after 150 generations.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_64x4_gated_polish_0.275m_then_0.2875_0.30m_seed4"
    log, knots = _gated_polish_record(fitness, name, "seed4", 12, 0.275)
    polished, at_02875, at_030 = (
        knots[k] for k in ("polished", "next_stage0_best_knots", "next_stage1_best_knots")
    )
    assert not log["polish"]["unchanged"]
    assert log["next_config"]["heights"] == [0.2875, 0.3] and log["next_config"]["split_failed"] == 0
    assert [log[k]["band_m"] for k in ("sweep_start", "sweep_polished")] == [[-0.025, 0.005], [-0.025, 0.01]]
    for knots, height, record in (
        (polished, 0.275, log["polish"]),
        (at_02875, 0.2875, log["next"][0]),
        (at_030, 0.30, log["next"][1]),
    ):
        m = fitness.metrics(jnp.asarray(knots)[None], height)
        assert bool(m.success[0]) and record["success"], height
        assert float(m.utility[0]) == pytest.approx(record["best_utility"], rel=0.01), height
        assert float(m.body_contact_time[0]) == 0.0, height
    assert [s["generations"] for s in log["next"]] == [0, 150]
    assert all(s["check"]["replay"]["success"] for s in log["next"])


def _gpu_fast_preset_run(name, device, seed, fitness):
    """A stopped GPU run of the Laikago fast preset (MJX, population 2048): its curriculum record, checked."""
    record = _result_json(f"{name}_metrics.json")
    assert record["device"] == device and record["baseline"] is None and record["stopped"]
    jsonschema.validate(record, report.METRICS_SCHEMA)
    run = record["curriculum"]
    assert (run["backend"], run["population"], run["planned_stages"]) == ("mjx", 2048, 12)
    config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
    assert (config.population, config.seed, config.backend) == (2048, seed, "mjx")
    assert config.fitness_options == fitness.options
    return run


def _fast_preset_fitness(laikago):
    """The Laikago's task and native fitness under the fast preset's utility and success test, at
    the scene's solver (``AS_RECORDED``)."""
    from experiments.presets import PRESETS, task_preset

    task = dataclasses.replace(
        laikago, max_body_contact=task_preset("fast", laikago.name)["max_body_contact"]
    )
    options = mc.FitnessOptions(**PRESETS["fast"]["fitness"][laikago.name], native_iterations=None)
    return task, mc.make_fitness(task, 20, "native", options=options)


def test_c_mujoco_at_the_scenes_iterations_is_unconverged_on_the_box(laikago):
    # benchmarks/results/solver_convergence_laikago_cpu.json (docs/RESULTS.md): the 25 mm chain's
    # 0.325 m jump, found natively at the scene's 4 Newton iterations, succeeds there only. With the
    # cap at 6 or 20 (C MuJoCo stops at its tolerance, so the two agree) the same knots fail.
    task, fitness = _fast_preset_fitness(laikago)
    knots = _result_knots(
        "laikago_cpu_native_256_0.325-0.40m_from_0.30m_knots.npz", "curriculum_stage0_best_knots"
    )
    assert task.mj_model.opt.iterations == 4
    assert bool(fitness.metrics(knots[None], 0.325).success[0])
    options = fitness.options
    converged = [
        mc.make_fitness(task, 20, "native", options=dataclasses.replace(options, iterations=n)).metrics(
            knots[None], 0.325
        )
        for n in (6, 20)
    ]
    assert not any(bool(m.success[0]) for m in converged)
    assert float(converged[0].utility[0]) == float(converged[1].utility[0])
    assert float(converged[0].utility[0]) < float(fitness.metrics(knots[None], 0.325).utility[0]) - 5.0
    # The native default is that converged cap; MJX keeps the scene's.
    native_default = dataclasses.replace(options, native_iterations=mc.NATIVE_ITERATIONS)
    default = mc.make_fitness(task, 20, "native", options=native_default)
    assert default.task.mj_model.opt.iterations == mc.NATIVE_ITERATIONS == 20
    assert float(default.metrics(knots[None], 0.325).utility[0]) == float(converged[1].utility[0])
    assert mc.make_fitness(task, 20, "mjx", options=native_default).task.mj_model.opt.iterations == 4
    # The check's C replay at the run's cap passes the jump; at a converged cap it fails it, and its
    # perturbed episodes stay on the run's physics either way.
    config = mc.CheckConfig(episodes=0)
    env = mc.EnvParams(box_height=0.325)
    plain = mc.make_check(task, 20, "native", options, config)(knots, env, 0)
    capped = mc.make_check(task, 20, "native", options, config, replay_iterations=20)(knots, env, 0)
    assert plain["replay"]["success"] and not capped["replay"]["success"]
    defaulted = mc.make_check(task, 20, "native", native_default, config)(knots, env, 0)
    assert defaulted["replay"]["utility"] == capped["replay"]["utility"]
    assert capped["replay"]["utility"] == pytest.approx(float(converged[1].utility[0]), abs=1e-4)
    assert mc.check.replay_options(options) is options
    assert mc.check.replay_options(options, 20).iterations == 20
    with pytest.raises(ValueError, match="replay iterations"):
        mc.check.replay_options(options, 0)


def test_the_25mm_chain_jumps_succeed_on_their_own_boxes_under_the_fast_preset(laikago):
    # The run from the 0.30 m jump in 25 mm steps (docs/RESULTS.md): each stage's best passes the
    # fast preset's test (settled at the goal, upright, trunk on the box at most 0.1 s) on its box;
    # the 0.35 m jump on the 0.3625 m box too, the 0.40 m vault on no box 12.5 mm off.
    task, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_256_0.325-0.40m_from_0.30m_knots.npz"
    for stage, height in enumerate((0.325, 0.35, 0.375, 0.40)):
        knots = _result_knots(name, f"curriculum_stage{stage}_best_knots")
        m = fitness.metrics(knots[None], height)
        assert bool(m.success[0]), height
        assert float(m.body_contact_time[0]) <= 0.1 and float(m.goal_distance[0]) < task.success_radius
    r = mc.height_sweep(fitness, _result_knots(name, "curriculum_stage1_best_knots"), 0.35, [0.0, 0.0125])
    assert r["success"] == [True, True]
    r = mc.height_sweep(fitness, _result_knots(name, "curriculum_stage3_best_knots"), 0.40, [-0.0125, 0.0])
    assert r["success"] == [False, True] and r["band_m"] == [0.0, 0.0]


def test_the_fast_preset_run_from_flat_ground_is_as_recorded(laikago):
    # The fast preset's run from flat ground, seed 0 (docs/RESULTS.md): its bests for 0 to 0.20 m
    # pass the preset's test on their boxes; its 0.25 m best stays on the box, 0.45 m short.
    task, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_from_flat_seed0_knots.npz"
    for i, height in enumerate((0.0, 0.05, 0.10, 0.15, 0.20, 0.25)):
        m = fitness.metrics(_result_knots(name, f"curriculum_stage{i}_best_knots")[None], height)
        assert bool(m.success[0]) == (i < 5), height
    # A failed best's end is chaotic: float64 C MuJoCo on another CPU ends it elsewhere (0.445 m short
    # where the run was scored, its trunk never on the box; 0.439 m and 24 ms on an AMD EPYC); its
    # outcome, far short and never high, does not change.
    assert float(m.goal_distance[0]) > 0.4 and float(m.max_height[0]) < 0.6
    # Seed 1: 0 and 0.05 m solved; its 0.10 m best ends outside the success radius (27 mm outside
    # where the run was scored, 0.76 m from the goal on an AMD EPYC: the same chaos).
    name = "laikago_cpu_native_fast_preset_from_flat_seed1_knots.npz"
    for i, height in enumerate((0.0, 0.05, 0.10)):
        m = fitness.metrics(_result_knots(name, f"curriculum_stage{i}_best_knots")[None], height)
        assert bool(m.success[0]) == (i < 2), height
    assert task.success_radius == 0.25 < float(m.goal_distance[0])


def test_the_split_run_from_flat_ground_is_as_recorded(laikago):
    # Seed 1 again with its failed step split (docs/RESULTS.md): the same first three stages as the
    # run without splits, then 0.075 m inserted and solved, 0.10 m solved on the retry, 0.15 m
    # failed on the box, and 0.125 m inserted and solved.
    _, fitness = _fast_preset_fitness(laikago)
    split = "laikago_cpu_native_fast_preset_split_seed1_knots.npz"
    plain = "laikago_cpu_native_fast_preset_from_flat_seed1_knots.npz"
    for i in range(3):
        key = f"curriculum_stage{i}_best_knots"
        np.testing.assert_array_equal(_result_knots(split, key), _result_knots(plain, key))
    outcomes = ((2, 0.10, False), (3, 0.075, True), (4, 0.10, True), (5, 0.15, False), (6, 0.125, True))
    metrics = {}
    for i, height, solved in outcomes:
        m = fitness.metrics(_result_knots(split, f"curriculum_stage{i}_best_knots")[None], height)
        assert bool(m.success[0]) == solved, (i, height)
        assert float(m.body_contact_time[0]) == 0.0
        metrics[i] = m
    assert float(metrics[4].goal_distance[0]) < 0.05 and float(metrics[4].max_height[0]) > 0.6
    assert float(metrics[5].goal_distance[0]) == pytest.approx(0.496, abs=0.001)
    assert float(metrics[6].max_height[0]) > 0.7


class _RecordedEnd(NamedTuple):
    goal_distance: np.ndarray  # (1,), m
    final_position: np.ndarray  # (1, 3), m


def _assert_outcomes_as_recorded(got, recorded, what):
    """``got`` and ``recorded`` (successes) agree in all but ``_flips_allowed`` places."""
    flips = [i for i, (g, r) in enumerate(zip(got, recorded, strict=True)) if bool(g) != bool(r)]
    assert len(flips) <= _flips_allowed(len(got)), (what, flips, list(got), list(recorded))


def _assert_stages_as_recorded(fitness, name, stages):
    """Each stage's best in ``{name}_knots.npz`` gives, on its own box, the recorded outcome (and a
    success its recorded time of the trunk on the box); the successes' utilities match the record.

    An open-loop jump is chaotic across CPUs' float paths (``FLIPS_ALLOWED``): so all outcomes but
    one (one more per 12) must match, and the median relative error of the utilities of the
    successes that replay must be within 1%: a change to the physics or the scoring moves them all.

    Returns, by stage index, the recorded ends of the stages recorded as failed (``goal_distance``
    and ``final_position`` shaped as a batch of one, as in ``Metrics``), for the caller's checks of
    where each failure ended: a failure's end is where chaos shows first.
    """
    failed, errors, got = {}, [], []
    for stage in stages:
        knots = _result_knots(f"{name}_knots.npz", f"curriculum_stage{stage['index']}_best_knots")
        m = fitness.metrics(knots[None], stage["env"]["box_height"])
        got.append(bool(m.success[0]))
        if stage["success"] and got[-1]:  # a failed end is chaotic across CPUs; a success settles
            errors.append(abs(float(m.utility[0]) / stage["best_utility"] - 1.0))
            # The trunk's time on the box, in 2 ms control steps: the recorded one (0 in most runs).
            assert float(m.body_contact_time[0]) == pytest.approx(stage["body_contact_time_s"], abs=1e-3)
        elif not stage["success"]:
            failed[stage["index"]] = _RecordedEnd(
                goal_distance=np.array([stage["goal_distance"]]),
                final_position=np.array([stage["final_position"]]),
            )
    _assert_outcomes_as_recorded(got, [s["success"] for s in stages], name)
    assert not errors or float(np.median(errors)) <= 0.01, errors
    return failed


def _from_flat_record(name, seed):
    """A fast-preset run's record from the home pose with ``seed``, and its stages' box heights."""
    record = _result_json(f"{name}_metrics.json")
    assert record["config"]["preset"] == "fast" and record["config"]["config"]["seed"] == seed
    assert record["config"]["initial_knots"] is None  # from the home pose, not from another run
    return record, [s["env"]["box_height"] for s in record["stages"]]


def _from_flat_run(name, seed):
    """A fast-preset run's curriculum record (the CLI's files) from the home pose with ``seed``, and
    its stages' box heights."""
    saved = _result_json(f"{name}_config.json")
    assert saved["preset"] == "fast" and saved["config"]["seed"] == seed and saved["initial_knots"] is None
    record = _result_json(f"{name}_metrics.json")["curriculum"]
    return record, [s["env"]["box_height"] for s in record["stages"]]


def test_the_split_run_continued_from_its_0125m_jump_is_as_recorded(laikago):
    # The split run went on from its 0.125 m best to 0.40 m (docs/RESULTS.md): every stage's best
    # gives, on its own box, the outcome that the run recorded (and a success its utility); the trunk
    # of a success never touches the box.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_split_seed1_cont"
    record = _result_json(f"{name}_metrics.json")
    np.testing.assert_array_equal(
        np.asarray(record["config"]["initial_knots"], np.float32),
        _result_knots("laikago_cpu_native_fast_preset_split_seed1_knots.npz", "curriculum_stage6_best_knots"),
    )
    heights = [s["env"]["box_height"] for s in record["stages"]]
    assert heights[:7] == [0.125, 0.1375, 0.15, 0.2, 0.25, 0.275, 0.3]
    failed = _assert_stages_as_recorded(fitness, name, record["stages"])
    assert all(float(m.goal_distance[0]) > 0.25 for m in failed.values())
    assert all(s["success"] and s["body_contact_time_s"] == 0.0 for s in record["stages"][:7])
    # It finished: the 0.40 m box, the configured target, solved last.
    assert record["done"] and record["solved"]
    assert heights[-1] == 0.4 and record["stages"][-1]["success"] and record["stages"][-1]["planned"] == 10


def test_the_seed2_run_from_flat_ground_is_as_recorded(laikago):
    # The fast preset from flat ground, seed 2, one run to its end (docs/RESULTS.md): every planned
    # box to 0.275 m and an inserted 0.2875 m solved, three failed steps rescued by splits, then the
    # 0.30 m box and three smaller steps below it failed until no split was left.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_from_flat_seed2"
    record, heights = _from_flat_record(name, 2)
    stages = record["stages"]
    assert heights[:13] == [0.0, 0.05, 0.1, 0.15, 0.125, 0.15, 0.2, 0.25, 0.225, 0.25, 0.275, 0.3, 0.2875]
    np.testing.assert_allclose(heights[13:], [0.3, 0.29375, 0.290625, 0.2890625])
    planned = [0, 1, 2, 3, None, 3, 4, 5, None, 5, 6, 7, None, 7, None, None, None]  # None: inserted
    assert [s["planned"] for s in stages] == planned
    assert record["splits_used"] == 6 and record["done"] and not record["solved"]
    failed = _assert_stages_as_recorded(fitness, name, stages)
    # Each of the first three failed steps was split, the inserted box solved: the 0.15 m best ends at
    # the goal but too fast (0.56 m/s), the 0.25 m best astride the box's far edge, the 0.30 m best
    # beyond the goal. From the 0.2875 m jump, every box from 0.289 to 0.30 m ends astride the edge.
    failed_stages = [s for s in stages if not s["success"]]
    assert [s["env"]["box_height"] for s in failed_stages[:3]] == [0.15, 0.25, 0.3]
    assert failed_stages[0]["goal_distance"] < 0.25 and failed_stages[0]["end_speed"] > 0.5
    assert failed_stages[1]["goal_distance"] > 0.4 and failed_stages[2]["goal_distance"] > 0.25
    assert [s["index"] for s in failed_stages[3:]] == [13, 14, 15, 16]
    assert all(s["goal_distance"] > 0.4 for s in failed_stages[3:])
    assert all(float(failed[i].goal_distance[0]) > 0.25 for i in (13, 14, 15, 16))
    assert stages[12]["success"] and all(s["success"] for s in stages if s["planned"] in (0, 1, 2, 4, 6))


def test_the_seed3_run_from_flat_ground_is_as_recorded(laikago):
    # The fast preset from flat ground, seed 3, one run to its end (docs/RESULTS.md): every planned
    # box to 0.35 m solved, four of them by the retimed warm start alone; the 0.375 m box failed (the
    # forelegs propped on its near edge) and so did the 0.3625 m box its split inserted (beyond the
    # goal); a smaller step would have been under the minimum, so the run ended there.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_native_fast_preset_from_flat_seed3"
    record, heights = _from_flat_record(name, 3)
    stages = record["stages"]
    assert heights == [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.275, 0.3, 0.325, 0.35, 0.375, 0.3625]
    assert [s["planned"] for s in stages] == [*range(11), None]  # None: inserted by the split
    assert record["splits_used"] == 1 and record["done"] and not record["solved"]
    assert all(s["success"] for s in stages[:10]) and not stages[10]["success"] and not stages[11]["success"]
    assert [s["index"] for s in stages if s["success"] and s["generations"] == 0] == [4, 6, 8, 9]
    failed = _assert_stages_as_recorded(fitness, name, stages)
    # 0.375 m: in front of the box, far from the goal; 0.3625 m: past the goal by over the radius.
    assert float(failed[10].goal_distance[0]) > 1.0
    assert float(failed[10].final_position[0, 0]) < laikago.box_near_x
    assert float(failed[11].goal_distance[0]) > 0.25
    assert float(failed[11].final_position[0, 0]) > laikago.goal_position[0] + 0.25
    assert all(s["check"]["replay"]["success"] for s in stages[:10])


def test_the_seed5_run_from_flat_ground_is_as_recorded(laikago):
    # The fast preset from flat ground, seed 5, one run to its end (docs/RESULTS.md): every box to
    # 0.2375 m solved, 0.10 m after a split; the 0.25 m box failed from the 0.20, 0.225 and 0.2375 m
    # jumps (twice beyond the goal, once astride the box), and a smaller step was under the minimum.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_from_flat_seed5"
    record, heights = _from_flat_run(name, 5)
    stages = record["stages"]
    np.testing.assert_allclose(
        heights, [0.0, 0.05, 0.1, 0.075, 0.1, 0.15, 0.2, 0.25, 0.225, 0.25, 0.2375, 0.25]
    )
    assert [s["planned"] for s in stages] == [0, 1, 2, None, 2, 3, 4, 5, None, 5, None, 5]  # None: inserted
    assert record["failed_stage"] == 7 and not record["solved"] and record["stopped"] is None
    assert [s["index"] for s in stages if not s["success"]] == [2, 7, 9, 11]
    failed = _assert_stages_as_recorded(fitness, name, stages)
    goal_x = laikago.goal_position[0]
    assert float(failed[9].final_position[0, 0]) > goal_x + 0.25  # beyond the goal
    assert laikago.box_near_x < float(failed[11].final_position[0, 0]) < goal_x - 0.25  # astride
    assert all(s["check"]["replay"]["success"] for s in stages if s["success"])
    # Three more searches of the 0.25 m box from the 0.2375 m jump, none solved, each ending astride it:
    # population 1024 (seed 5), 256 with seed 7, and 128 scored over two boxes within 10 mm of 0.25 m.
    start = _result_knots(f"{name}_knots.npz", "curriculum_stage10_best_knots")
    for other, population, generations, episodes in (
        ("laikago_cpu_native_1024_0.25m_from_seed5_0.2375m", 1024, 100, 1),
        ("laikago_cpu_native_256_0.25m_from_seed5_0.2375m_seed7", 256, 300, 1),
        ("laikago_cpu_native_128x2_height0.01_0.25m_from_seed5_0.2375m", 128, 300, 2),
    ):
        saved = _result_json(f"{other}_config.json")
        np.testing.assert_array_equal(np.asarray(saved["initial_knots"], np.float32), start)
        assert saved["config"]["fitness_options"]["episodes"] == episodes
        run = _result_json(f"{other}_metrics.json")["curriculum"]
        assert run["population"] == population and len(run["stages"]) == 1
        assert (
            run["stages"][0]["generations"] == generations and run["stages"][0]["env"]["box_height"] == 0.25
        )
        m = _assert_stages_as_recorded(fitness, other, run["stages"])[0]
        assert laikago.box_near_x < float(m.final_position[0, 0]) < goal_x - 0.25, other
    # The jump polished over four boxes within 12.5 mm of 0.2375 m stands astride the box there (no
    # jump left), and the 0.25 m search from it ends astride the 0.25 m box.
    polish = "laikago_cpu_native_64x4_height0.0125_polish_0.2375m_then_0.25m_seed5"
    log = _result_json(f"{polish}_log.json")
    np.testing.assert_array_equal(_result_knots(f"{polish}_knots.npz", "start"), start)
    for key, height, record in (("polished", 0.2375, log["polish"]), ("next_best", 0.25, log["next"])):
        m = fitness.metrics(_result_knots(f"{polish}_knots.npz", key)[None], height)
        assert not bool(m.success[0]) and not record["success"], key
        assert float(m.utility[0]) == pytest.approx(record["best_utility"], rel=0.01), key
        assert laikago.box_near_x < float(m.final_position[0, 0]) < goal_x - 0.25, key
    assert not any(log["sweep_polished"]["success"]) and log["sweep_start"]["band_m"] == [0.0, 0.0]


def test_the_seed4_run_from_flat_ground_is_as_recorded(laikago):
    # The fast preset from flat ground, seed 4, one run to its end (docs/RESULTS.md): every box to
    # 0.275 m solved, the 0.15 and 0.20 m boxes after splits (the 0.20 m one through 0.1625 and
    # 0.175 m); then the 0.30 m box and the 0.2875 m step below it failed, and a smaller step was
    # under the minimum. Every failure ends on the box or astride it, short of the goal.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_from_flat_seed4"
    record, heights = _from_flat_run(name, 4)
    stages = record["stages"]
    np.testing.assert_allclose(
        heights, [0.0, 0.05, 0.1, 0.15, 0.125, 0.15, 0.2, 0.175, 0.1625, 0.175, 0.2, 0.25, 0.275, 0.3, 0.2875]
    )
    planned = [0, 1, 2, 3, None, 3, 4, None, None, None, 4, 5, 6, 7, None]  # None: inserted
    assert [s["planned"] for s in stages] == planned
    assert record["failed_stage"] == 13 and not record["solved"] and record["stopped"] is None
    assert [s["index"] for s in stages if not s["success"]] == [3, 6, 7, 13, 14]
    failed = _assert_stages_as_recorded(fitness, name, stages)
    for i, m in failed.items():
        assert laikago.box_near_x < float(m.final_position[0, 0]) < laikago.goal_position[0] - 0.25, i
    assert all(s["check"]["replay"]["success"] for s in stages if s["success"])
    assert stages[4]["generations"] == 0  # the 0.125 m box: solved by the retimed 0.10 m jump


def _continuation_record(name, seed, start, key):
    """A fast-preset run's saved configuration and curriculum record (the CLI's files), checked to
    have run with ``seed`` from the knots ``key`` of ``{start}_knots.npz``."""
    saved = _result_json(f"{name}_config.json")
    assert saved["preset"] == "fast" and saved["config"]["seed"] == seed
    np.testing.assert_array_equal(
        np.asarray(saved["initial_knots"], np.float32), _result_knots(f"{start}_knots.npz", key)
    )
    return saved, _result_json(f"{name}_metrics.json")["curriculum"]


def test_the_seed4_chain_after_the_gated_polish_is_as_recorded(laikago):
    # From the 0.30 m jump that followed the gated polish of seed 4's 0.275 m jump (docs/RESULTS.md,
    # "the rest of that chain"): 0.325 m solved after its failed best was retimed, 0.35 m failed,
    # the inserted 0.3375 m solved by the retimed start, 0.35 m failed again; both failures stand in
    # front of the box with the front feet on it, far short of the goal.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_seed4_cont_0.325-0.40m_from_polished_0.30m"
    _, record = _continuation_record(
        name,
        4,
        "laikago_cpu_native_64x4_gated_polish_0.275m_then_0.2875_0.30m_seed4",
        "next_stage1_best_knots",
    )
    stages = record["stages"]
    np.testing.assert_allclose([s["env"]["box_height"] for s in stages], [0.325, 0.35, 0.3375, 0.35])
    assert [s["planned"] for s in stages] == [0, 1, None, 1]
    assert [s["success"] for s in stages] == [True, False, True, False]
    assert record["failed_stage"] == 1 and not record["solved"] and record["stopped"] is None
    assert stages[0]["final_retime"]["success"] and stages[2]["generations"] == 0
    failed = _assert_stages_as_recorded(fitness, name, stages)
    for i, m in failed.items():
        assert float(m.final_position[0, 0]) < laikago.box_near_x + 0.1, i
        assert float(m.goal_distance[0]) > 1.0, i
    assert all(s["check"]["replay"]["success"] for s in stages if s["success"])


def test_the_polish_option_run_from_seed4s_03375m_jump_is_as_recorded(laikago):
    # docs/RESULTS.md, "the same place with the polish as an option of the run": from the chain's
    # 0.3375 m jump, 0.35 m failed; the jump, polished, succeeds on its own box and no other within
    # 12.5 mm (the start: two of them); the 0.35 m retry from it ended astride the box, 0.48 m short.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_polish_failed_seed4_0.3375-0.40m"
    saved, record = _continuation_record(
        name,
        4,
        "laikago_cpu_native_fast_preset_seed4_cont_0.325-0.40m_from_polished_0.30m",
        "curriculum_stage2_best_knots",
    )
    assert saved["config"]["polish_failed"]["limit"] == 2
    stages = record["stages"]
    np.testing.assert_allclose([s["env"]["box_height"] for s in stages], [0.3375, 0.35, 0.35])
    assert [s["planned"] for s in stages] == [0, 1, 1] and [s["success"] for s in stages] == [
        True,
        False,
        False,
    ]
    (polish,) = record["polishes"]
    assert (polish["stage"], polish["failed_stage"], polish["used"]) == (0, 1, True)
    failed = _assert_stages_as_recorded(fitness, name, stages)
    assert float(failed[2].goal_distance[0]) == pytest.approx(0.48, abs=0.05)
    assert float(failed[1].goal_distance[0]) > 1.0
    polished = _result_knots(f"{name}_knots.npz", "curriculum_polish0_knots")
    # The retry started at the polished jump retimed (one knot interval later from knot 1).
    shift = stages[2]["retime"]["shift"]
    assert (shift["direction"], shift["index"], shift["length"]) == ("delay", 1, 1)
    stack, shifts = mc.retime.candidates(polished, 1)
    retimed = stack[shifts.index(mc.retime.Shift("delay", 1, 1))]
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_stage2_initial_knots"), retimed
    )
    sweep = _result_json(f"{name}_sweep.json")
    offsets = [-0.0125, -0.01, -0.0025, 0.0, 0.0025, 0.0125]
    for key, knots in (
        ("start", _result_knots(f"{name}_knots.npz", "curriculum_stage0_best_knots")),
        ("polished", polished),
    ):
        r = mc.height_sweep(fitness, knots, 0.3375, offsets)
        recorded = dict(zip(sweep[key]["offsets_m"], sweep[key]["success"], strict=True))
        assert r["success"] == [recorded[o] for o in offsets], key
    assert sweep["polished"]["success"].count(True) == 1 and sweep["start"]["success"].count(True) == 4


def test_the_polish_option_run_from_flat_ground_seed6_is_as_recorded(laikago):
    # docs/RESULTS.md, "the fast preset from flat ground with the polish option, seed 6": 0 to
    # 0.15 m solved; 0.20 m failed, then, after the 0.15 m jump's polish, solved on the retry; 0.25 m
    # failed with the front feet on the box, far short, again after the 0.20 m jump's polish (which
    # returned it unchanged); the 0.225 and 0.2125 m steps below it failed, and no smaller split.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_polish_failed_seed6_from_flat"
    record, heights = _from_flat_run(name, 6)
    assert _result_json(f"{name}_config.json")["config"]["polish_failed"]["limit"] == 2
    np.testing.assert_allclose(heights, [0.0, 0.05, 0.1, 0.15, 0.2, 0.2, 0.25, 0.25, 0.225, 0.2125])
    stages = record["stages"]
    assert [s["planned"] for s in stages] == [0, 1, 2, 3, 4, 4, 5, 5, None, None]
    assert [s["index"] for s in stages if not s["success"]] == [4, 6, 7, 8, 9]
    assert record["stopped"] is None and not record["solved"] and record["failed_stage"] == 6
    first, second = record["polishes"]
    assert (first["stage"], first["failed_stage"], first["used"], first["changed"]) == (3, 4, True, True)
    assert (second["stage"], second["failed_stage"], second["used"], second["changed"]) == (5, 6, True, False)
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_polish1_knots"),
        _result_knots(f"{name}_knots.npz", "curriculum_stage5_best_knots"),
    )
    failed = _assert_stages_as_recorded(fitness, name, stages)
    for i in (6, 7):
        assert float(failed[i].goal_distance[0]) > 1.0
        assert float(failed[i].final_position[0, 0]) < laikago.box_near_x + 0.1
    assert all(s["check"]["replay"]["success"] for s in stages if s["success"])
    # The retry started at the polished 0.15 m jump, retimed (knots 7 to 11 dropped).
    shift = stages[5]["retime"]["shift"]
    assert (shift["direction"], shift["index"], shift["length"]) == ("advance", 7, 5)
    polished = _result_knots(f"{name}_knots.npz", "curriculum_polish0_knots")
    stack, shifts = mc.retime.candidates(polished, 5)
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_stage5_initial_knots"),
        stack[shifts.index(mc.retime.Shift("advance", 7, 5))],
    )
    # The second 0.25 m try started where the first did: the unchanged 0.20 m jump, retimed alike.
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_stage7_initial_knots"),
        _result_knots(f"{name}_knots.npz", "curriculum_stage6_initial_knots"),
    )


def test_the_seed7_run_from_flat_ground_is_as_recorded(laikago):
    # docs/RESULTS.md, "the fast preset from flat ground, seed 7": 0 to 0.10 m solved; 0.15 m
    # failed, then solved after its split step of 0.125 m; 0.20 m failed, and so did its split step
    # of 0.175 m twice, around a 0.1625 m step that the retimed 0.15 m jump solved with no
    # generation; a smaller step would be under the preset's minimum, so the run ended there.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_from_flat_seed7"
    record, heights = _from_flat_run(name, 7)
    np.testing.assert_allclose(heights, [0.0, 0.05, 0.1, 0.15, 0.125, 0.15, 0.2, 0.175, 0.1625, 0.175])
    stages = record["stages"]
    assert [s["planned"] for s in stages] == [0, 1, 2, 3, None, 3, 4, None, None, None]
    assert [s["index"] for s in stages if not s["success"]] == [3, 6, 7, 9]
    assert record["stopped"] is None and not record["solved"] and record["failed_stage"] == 6
    assert stages[8]["generations"] == 0 and stages[8]["success"]
    failed = _assert_stages_as_recorded(fitness, name, stages)
    # Each of the three failures at 0.175 and 0.20 m ended on the box, short of the goal beyond it.
    for i in (6, 7, 9):
        assert float(failed[i].goal_distance[0]) > 0.4
        assert laikago.box_near_x < float(failed[i].final_position[0, 0]) < laikago.box_far_x + 0.1
    assert all(s["check"]["replay"]["success"] for s in stages if s["success"])
    # The 0.1625 m step started at the solved 0.15 m jump, retimed, and that start solved it.
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_stage8_best_knots"),
        _result_knots(f"{name}_knots.npz", "curriculum_stage8_initial_knots"),
    )
    shift = stages[8]["retime"]["shift"]
    assert (shift["direction"], shift["index"], shift["length"]) == ("delay", 16, 3)
    stack, shifts = mc.retime.candidates(
        _result_knots(f"{name}_knots.npz", "curriculum_stage5_best_knots"), 5
    )
    np.testing.assert_array_equal(
        _result_knots(f"{name}_knots.npz", "curriculum_stage8_initial_knots"),
        stack[shifts.index(mc.retime.Shift("delay", 16, 3))],
    )


def test_the_seed7_run_resumed_with_same_start_backtracks_is_as_recorded(laikago):
    # docs/RESULTS.md, "seed 7's run with backtracks": the finished seed-7 run resumed with three
    # backtracks under their first rule (a failed redo redone from the same start), stopped in the
    # third. Its first ten stages are the run's own; the two redos of the 0.15 m box, from stage 5's
    # start, each ended astride the box, short of the goal beyond it.
    name = "laikago_cpu_native_fast_preset_from_flat_seed7_backtrack_same_start"
    before = "laikago_cpu_native_fast_preset_from_flat_seed7"
    fitness, record, heights = _seed7_with_backtracks(laikago, name, 3)
    np.testing.assert_allclose(
        heights, [0.0, 0.05, 0.1, 0.15, 0.125, 0.15, 0.2, 0.175, 0.1625, 0.175, 0.15, 0.15]
    )
    stages = record["stages"]
    # The same records (the field added with backtracks aside: null in each of them).
    assert [{k: v for k, v in st.items() if k != "redo_of"} for st in stages[:10]] == _result_json(
        f"{before}_metrics.json"
    )["curriculum"]["stages"]
    assert all(st["redo_of"] is None for st in stages[:10])
    for i in range(10):
        key = f"curriculum_stage{i}_best_knots"
        np.testing.assert_array_equal(
            _result_knots(f"{name}_knots.npz", key), _result_knots(f"{before}_knots.npz", key)
        )
    assert [s.get("redo_of") for s in stages[10:]] == [5, 5] and record["stopped"]["redo_of"] == 5
    start = _result_knots(f"{name}_knots.npz", "curriculum_stage5_initial_knots")
    for i in (10, 11):
        np.testing.assert_array_equal(
            _result_knots(f"{name}_knots.npz", f"curriculum_stage{i}_initial_knots"), start
        )
        assert not stages[i]["success"] and stages[i]["generations"] == 300
    _assert_astride(laikago, _assert_stages_as_recorded(fitness, name, stages[10:]), (10, 11), 0.1)


def _seed7_with_backtracks(laikago, name, backtracks):
    """The fast preset's fitness, and the record and box heights of seed 7's run resumed with
    ``backtracks``."""
    _, fitness = _fast_preset_fitness(laikago)
    record, heights = _from_flat_run(name, 7)
    assert _result_json(f"{name}_config.json")["config"]["backtrack"] == backtracks
    return fitness, record, heights


def _assert_astride(laikago, failed, indices, margin):
    """The recorded failures ``indices`` ended astride the box, the torso at most ``margin`` m past
    its far edge (m), short of the goal."""
    for i in indices:
        assert float(failed[i].goal_distance[0]) > 0.4
        assert laikago.box_near_x < float(failed[i].final_position[0, 0]) < laikago.box_far_x + margin


def test_the_seed7_run_resumed_with_backtracks_is_as_recorded(laikago):
    # docs/RESULTS.md, "seed 7's run with backtracks": the finished seed-7 run resumed with four.
    # The first redid the 0.15 m box from stage 5's start and failed, as under the first rule, to
    # the bit; the second went one jump back, redid the 0.125 m box from stage 4's start and solved
    # it; from that jump the run solved 0.15, 0.1625, 0.175 and 0.20 m, the boxes it had failed.
    name = "laikago_cpu_native_fast_preset_from_flat_seed7_backtrack"
    first_rule = "laikago_cpu_native_fast_preset_from_flat_seed7_backtrack_same_start"
    fitness, record, heights = _seed7_with_backtracks(laikago, name, 4)
    stages = record["stages"]
    assert stages[:10] == _result_json(f"{first_rule}_metrics.json")["curriculum"]["stages"][:10]
    np.testing.assert_allclose(heights[10:16], [0.15, 0.125, 0.15, 0.1625, 0.175, 0.2])
    assert [s["redo_of"] for s in stages[10:16]] == [5, 4, None, None, None, None]
    assert [s["success"] for s in stages[10:16]] == [False, True, True, True, True, True]

    def knots(run, i, which="best"):
        return _result_knots(f"{run}_knots.npz", f"curriculum_stage{i}_{which}_knots")

    # The first redo is the first rule's, to the bit; each redo starts at its stage's own start.
    np.testing.assert_array_equal(knots(name, 10), knots(first_rule, 10))
    np.testing.assert_array_equal(knots(name, 10, "initial"), knots(name, 5, "initial"))
    np.testing.assert_array_equal(knots(name, 11, "initial"), knots(name, 4, "initial"))
    assert not np.array_equal(knots(name, 11), knots(name, 4))
    # The line of starts, as the backtrack read it: 0.15 m from the new 0.125 m jump, and so on.
    results = [mc.StageResult.from_json(dict(st, **_arrays(name, st["index"]))) for st in stages]
    assert [cur._started_from(results, i) for i in range(11, 16)] == [2, 11, 12, 13, 14]
    # Then 0.25 m failed, astride the box; its split's 0.225 m step was solved, 0.25 m failed again
    # from it and so did the 0.2375 m step split below; the third backtrack redid 0.225 m from
    # stage 17's start and solved it; the 0.2375 m retry failed from that jump, and the fourth and
    # last backtrack redid 0.225 m from the same start and failed: the run ended there.
    np.testing.assert_allclose(heights[16:], [0.25, 0.225, 0.25, 0.2375, 0.225, 0.2375, 0.225])
    assert [s["success"] for s in stages[16:]] == [False, True, False, False, True, False, False]
    assert [s["redo_of"] for s in stages[16:]] == [None, None, None, None, 17, None, 17]
    for redo in (20, 22):
        np.testing.assert_array_equal(knots(name, redo, "initial"), knots(name, 17, "initial"))
        assert not np.array_equal(knots(name, redo), knots(name, 17))
    assert record["stopped"] is None and not record["solved"] and len(stages) == 23
    # Each failure from 0.15 m up but the last: astride the box, the torso just past its far edge.
    failed = _assert_stages_as_recorded(fitness, name, stages[10:])
    _assert_astride(laikago, failed, (10, 16, 18, 19, 21), 0.15)
    assert all(st["check"]["replay"]["success"] for st in stages if st["success"])
    # The last: over the box and at the goal (0.08 m), but still moving at the end, 0.514 m/s
    # against the settle test's 0.5; its failed best's retimings did no better.
    last = stages[22]
    assert last["goal_distance"] < 0.1 and last["body_contact_time_s"] == 0.0
    assert laikago.settle_speed < last["end_speed"] < laikago.settle_speed + 0.02
    assert not last["final_retime"]["success"] and last["final_retime"]["shift"] is None


def _arrays(name, index):
    """A recorded stage's arrays, under their ``metrics.json``-to-be names, for ``StageResult``."""
    with np.load(RESULTS / f"{name}_knots.npz") as z:
        keys = (
            "best_knots",
            "initial_knots",
            "best_per_generation",
            "mean_per_generation",
            "sigma_per_generation",
        )
        return {k: z[f"curriculum_stage{index}_{k}"] for k in keys}


def test_the_h200_fast_preset_run_from_flat_ground_is_as_recorded(laikago):
    # docs/RESULTS.md, "the fast preset from flat ground on one H200": MJX at population 2048,
    # seed 0, eight device calls, stopped in the 0.20 m stage. The 0 and 0.05 m bests are
    # calm enough that float64 C MuJoCo here scores them as the run's C replay on the H200's host
    # did; the 0.10 m best is not: knots 1e-6 rad apart both succeed and fail. The 0.15 m best, a
    # success on MJX, fails in C MuJoCo there and here alike, whatever the last bits of its knots.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_h200_mjx_fast_preset_from_flat_seed0"
    run = _gpu_fast_preset_run(name, "NVIDIA H200", 0, fitness)
    stages = run["stages"]
    assert [s["env"]["box_height"] for s in stages] == [0.0, 0.05, 0.1, 0.15]
    assert [s["generations"] for s in stages] == [35, 45, 15, 300] and all(s["success"] for s in stages)
    assert [s["check"]["replay"]["success"] for s in stages] == [True, True, True, False]
    # The 0.15 m stage was solved by the retime of its failed best, not by its search.
    assert stages[3]["final_retime"]["success"] and stages[3]["restarts"] == 1
    assert stages[3]["final_retime"]["utility_before"] < -200 < stages[3]["best_utility"]
    stopped = run["stopped"]
    assert (stopped["stage"], stopped["generation"], stopped["restarts"]) == (4, 270, 3)
    assert stopped["env"]["box_height"] == 0.2
    assert run["env_steps"] >= (35 + 45 + 15 + 300 + 270) * 2048 * 2000
    # The 0.20 m stage's best so far, J -16.6 in generation 15's batch on the H200, held for the
    # 255 generations after it: no single evaluation there accepted it (each look failed), and
    # here C MuJoCo flips it onto its back. An outlier of one batch.
    curve = _result_knots(f"{name}_knots.npz", "curriculum_stopped_best_per_generation")
    assert len(curve) == 270 and int(np.argmax(curve)) == 14
    assert (
        float(np.max(curve)) == pytest.approx(stopped["best_utility"], abs=1e-3)
        and stopped["best_utility"] > -17
    )
    assert np.median(curve) < -30
    outlier = _result_knots(f"{name}_knots.npz", "curriculum_stopped_best_knots")
    m = fitness.metrics(outlier[None], 0.2)  # J -228.4 here
    assert not bool(m.success[0]) and float(m.utility[0]) < -200 and float(m.min_uprightness[0]) < -0.9
    for s in stages:
        curve = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_per_generation")
        assert len(curve) == s["generations"]
    for s in [*stages[:2], stages[3]]:  # J -16.2585, -19.52, -230.47 here; -16.2588, -19.45, -230.58 there
        best = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_knots")
        m = fitness.metrics(best[None], s["env"]["box_height"])
        assert bool(m.success[0]) == s["check"]["replay"]["success"]
        assert float(m.utility[0]) == pytest.approx(s["check"]["replay"]["utility"], rel=0.01)
    rng = np.random.default_rng(0)
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage2_best_knots")
    noise = rng.standard_normal((15, *best.shape)).astype(np.float32)
    m = fitness.metrics(np.concatenate([best[None], best + np.float32(1e-6) * noise]), 0.1)
    success = np.asarray(m.success)
    assert 0 < success.sum() < len(success), success
    assert stages[2]["check"]["perturbed"]["diverged"] > 0
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage3_best_knots")
    m = fitness.metrics(best + np.float32(1e-6) * noise, 0.15)
    assert not np.asarray(m.success).any()
    np.testing.assert_allclose(np.asarray(m.utility), stages[3]["check"]["replay"]["utility"], rtol=0.01)


def test_the_h100_fast_preset_run_from_flat_ground_is_as_recorded(laikago):
    # docs/RESULTS.md, "the fast preset from flat ground on one H100": MJX at population 2048,
    # seed 1, two device calls on one machine, stopped as the 0.15 m stage began. The 0 and
    # 0.05 m bests are calm: float64 C MuJoCo here scores them as the run's C replay on the H100's
    # host did. The 0.10 m best passes here too, but knots 1e-6 rad apart both succeed and fail.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_h100_mjx_fast_preset_from_flat_seed1"
    run = _gpu_fast_preset_run(name, "NVIDIA H100 80GB HBM3", 1, fitness)
    stages = run["stages"]
    assert [s["env"]["box_height"] for s in stages] == [0.0, 0.05, 0.1]
    assert [s["generations"] for s in stages] == [45, 25, 50] and all(s["success"] for s in stages)
    assert [s["restarts"] for s in stages] == [0, 0, 0]
    assert all(s["check"]["replay"]["success"] for s in stages)
    assert sum(s["wall_time_s"] for s in stages) <= run["wall_time_s"]
    assert run["env_steps"] >= (45 + 25 + 50) * 2048 * 2000
    stopped = run["stopped"]
    assert (stopped["stage"], stopped["generation"]) == (3, 0) and stopped["env"]["box_height"] == 0.15
    for s in stages:
        curve = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_per_generation")
        assert len(curve) == s["generations"]
    for s in stages:  # J -14.00, -25.05, -21.42 here; -14.03, -25.04, -19.23 there
        best = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_knots")
        m = fitness.metrics(best[None], s["env"]["box_height"])
        assert bool(m.success[0])
        tol = 0.01 if s["index"] < 2 else 0.15
        assert float(m.utility[0]) == pytest.approx(s["check"]["replay"]["utility"], rel=tol)
    rng = np.random.default_rng(0)
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage2_best_knots")
    noise = rng.standard_normal((15, *best.shape)).astype(np.float32)
    m = fitness.metrics(best + np.float32(1e-6) * noise, 0.1)
    success = np.asarray(m.success)
    assert 0 < success.sum() < len(success), success
    # The 0.15 m stage's start (the best retiming of the 0.10 m jump) scored J -217 on MJX there;
    # C MuJoCo here lands the same knots beyond the 0.15 m box: the backends part on this motion.
    start = _result_knots(f"{name}_knots.npz", "curriculum_stopped_best_knots")
    assert stopped["best_utility"] == stopped["initial_utility"] < -200
    m = fitness.metrics(start[None], 0.15)
    assert bool(m.success[0]) and float(m.utility[0]) > -25


def test_the_replay_names_what_touches_the_box_at_the_end(laikago):
    # The H100 run's 0.05 m jump ends off the box; its 0.10 m jump, a success, ends with the left
    # hind foot on the box top (docs/RESULTS.md, "where the solved jumps end").
    task, fitness = _fast_preset_fitness(laikago)
    name = "laikago_h100_mjx_fast_preset_from_flat_seed1"
    check = mc.make_check(task, 20, "native", fitness.options, mc.CheckConfig(episodes=0))
    ends = []
    for index, height in ((1, 0.05), (2, 0.1)):
        best = _result_knots(f"{name}_knots.npz", f"curriculum_stage{index}_best_knots")
        replay = check(best, mc.EnvParams(box_height=height), index)["replay"]
        assert replay["success"]
        ends.append(replay["touching_box_at_end"])
    assert ends == [[], ["RL_foot"]]
    # The same two jumps under the test that asks for nothing on the box at the end: the 0.05 m
    # jump passes it, 10.8 mm clear; the 0.10 m jump fails it on that foot alone (its utility
    # and every other statistic unchanged), in the fitness and in the trajectory form alike.
    strict = dataclasses.replace(task, end_off_box=True)
    strict_fitness = mc.make_fitness(strict, 20, "native", options=fitness.options)
    for index, height, passes in ((1, 0.05, True), (2, 0.1, False)):
        best = _result_knots(f"{name}_knots.npz", f"curriculum_stage{index}_best_knots")[None]
        plain, m = fitness.metrics(best, height), strict_fitness.metrics(best, height, trajectory=True)
        assert bool(plain.success[0]) and bool(m.success[0]) is passes
        assert float(m.utility[0]) == float(plain.utility[0])
        assert (float(m.end_box_gap[0]) > mc.tasks.BODY_CONTACT_GAP) is passes
        assert float(m.end_box_gap[0]) == float(plain.end_box_gap[0])
        assert bool(strict.trajectory_success(m.trajectory, height)[0]) is passes
    with pytest.raises(ValueError, match="box_height"):
        strict.trajectory_success(m.trajectory)
    # The penalty that tells the search about the test charges per metre inside the 5 cm margin.
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage2_best_knots")[None]
    weighted = mc.make_fitness(
        task, 20, "native", options=dataclasses.replace(fitness.options, end_box_penalty=100.0)
    )
    for height in (0.1, 0.0):  # on flat ground nothing is charged
        plain, m = fitness.metrics(best, height), weighted.metrics(best, height)
        gap = float(plain.end_box_gap[0])
        charge = 100.0 * max(mc.fitness.END_BOX_MARGIN - gap, 0.0)
        assert float(m.utility[0]) == pytest.approx(float(plain.utility[0]) - charge, abs=1e-4)
        assert (charge > 4.9) is (height > 0)
    # Standing in the home pose on the floor in front of the box, nothing touches it; with the
    # trunk sunk into the box's top (its centre at the top, over the box's middle), the trunk does.
    home = np.asarray(task.mj_model.key("home").qpos)
    assert mc.check.touching_box(task, 0.2, home) == []
    sunk = home.copy()
    sunk[0], sunk[2] = 0.65, 0.40
    assert "trunk_collision" in mc.check.touching_box(task, 0.4, sunk)
    with pytest.raises(ValueError, match="qpos"):
        mc.check.touching_box(task, 0.2, home[:-1])


def test_the_end_off_box_run_on_the_010m_box_is_as_recorded(laikago):
    # docs/RESULTS.md, "where the solved jumps end": the H100 run's 0.05 m jump as the start of a
    # 0.10 m stage under --end-off-box (native, 2-core CPU, seed 1): solved in 10 generations, by a
    # jump that ends with all four feet on the floor beyond the box. The H100's own 0.10 m jump
    # (test above) ends with a hind foot on the box and fails this test.
    name = "laikago_cpu_native_end_off_box_0.10m_from_h100_0.05m_seed1"
    saved = _result_json(f"{name}_config.json")
    assert saved["end_off_box"] is True and saved["max_body_contact"] == 0.1
    task = dataclasses.replace(laikago, max_body_contact=0.1, end_off_box=True)
    config = mc.CurriculumConfig.from_dict(saved["config"])
    assert (config.backend, config.population, config.seed, config.heights) == ("native", 256, 1, (0.1,))
    start = _result_knots(
        "laikago_h100_mjx_fast_preset_from_flat_seed1_knots.npz", "curriculum_stage1_best_knots"
    )
    np.testing.assert_array_equal(np.asarray(saved["initial_knots"], np.float32), start)
    stage = _result_json(f"{name}_metrics.json")["curriculum"]["stages"][0]
    assert (
        stage["success"]
        and stage["generations"] == 10
        and stage["check"]["replay"]["touching_box_at_end"] == []
    )
    fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage0_best_knots")
    m = fitness.metrics(best[None], 0.1)
    assert bool(m.success[0]) and float(m.end_box_gap[0]) > 0.3  # 0.36 m
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], abs=1e-4)  # the same backend
    assert mc.check.touching_box(task, 0.1, np.asarray(m.final_qpos[0], np.float64)) == []


def test_seed_3s_end_off_box_runs_are_as_recorded(laikago):
    # docs/RESULTS.md, "where the solved jumps end": seed 3's 0.20 m jump as the start of the 0.25,
    # 0.275 and 0.30 m boxes under --end-off-box (native, 2-core CPU). Without a penalty the 0.275 m
    # stage's start fails on a hind foot 0.15 mm above the box alone, and 50 generations find no
    # better J; with --end-box-penalty 100 every box is solved (0.30 m after a split at 0.2875 m),
    # each jump ending clear of the box.
    stem = "laikago_cpu_native_end_off_box_{}0.25-0.30m_from_seed3_0.20m{}"
    start = _result_knots(
        "laikago_native_fast_preset_from_flat_seed3_knots.npz", "curriculum_stage4_best_knots"
    )
    task = dataclasses.replace(laikago, max_body_contact=0.1, end_off_box=True)
    for penalty, name in ((0.0, stem.format("", "_stopped")), (100.0, stem.format("penalty100_", ""))):
        saved = _result_json(f"{name}_config.json")
        assert saved["end_off_box"] is True
        np.testing.assert_array_equal(np.asarray(saved["initial_knots"], np.float32), start)
        config = mc.CurriculumConfig.from_dict(saved["config"])
        assert (config.seed, config.heights, config.fitness_options.end_box_penalty) == (
            3,
            (0.25, 0.275, 0.3),
            penalty,
        )
        run = _result_json(f"{name}_metrics.json")["curriculum"]
        fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
        if penalty == 0:
            assert [(s["env"]["box_height"], s["success"]) for s in run["stages"]] == [(0.25, True)]
            stopped = run["stopped"]
            assert (
                stopped["env"]["box_height"] == 0.275
                and stopped["best_utility"] == stopped["initial_utility"]
            )
            best = _result_knots(f"{name}_knots.npz", "curriculum_stopped_best_knots")
            m = fitness.metrics(best[None], 0.275)
            assert not bool(m.success[0]) and 0 < float(m.end_box_gap[0]) <= mc.tasks.BODY_CONTACT_GAP
            loose = mc.make_fitness(
                dataclasses.replace(task, end_off_box=False), 20, "native", options=config.fitness_options
            )
            assert bool(loose.metrics(best[None], 0.275).success[0])  # the new test alone fails it
            continue
        stages = run["stages"]
        assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages] == [
            (0.25, True, 20),
            (0.275, True, 0),
            (0.3, False, 300),
            (0.2875, True, 150),
            (0.3, True, 20),
        ]
        for s in stages:
            best = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_knots")
            m = fitness.metrics(best[None], s["env"]["box_height"])
            assert bool(m.success[0]) is s["success"]
            # Within float32 rounding across CPUs' vector code (FLIPS_ALLOWED), grown over 4 s.
            assert float(m.utility[0]) == pytest.approx(s["best_utility"], abs=1e-3)
            if s["success"]:
                assert float(m.end_box_gap[0]) > 0.05  # clear of the penalty's margin too


def test_a_gpu_run_folder_reads_on_this_cpu(tmp_path, laikago):
    # The H200 run's folder, checkpoints and all: the stopped run's result reads here although
    # its arrays were saved on a GPU, and it is the record's.
    import tarfile

    name = "laikago_h200_mjx_fast_preset_from_flat_seed0"
    with tarfile.open(RESULTS / f"{name}_run.tar.gz") as tar:
        tar.extractall(tmp_path, filter="data")
    folder = tmp_path / "run6"
    saved = json.loads((folder / "config.json").read_text())
    task = dataclasses.replace(laikago, max_body_contact=saved["max_body_contact"])
    config = mc.CurriculumConfig.from_dict(saved["config"])
    part = mc.stopped_result(task, config, folder / "checkpoints" / "curriculum")
    record = _result_json(f"{name}_metrics.json")["curriculum"]
    assert [s.generations for s in part.stages] == [s["generations"] for s in record["stages"]]
    assert part.stopped["stage"] == record["stopped"]["stage"] == 4
    assert part.stopped["best_knots"].shape == (20, 6)
    np.testing.assert_array_equal(
        part.stopped["best_knots"], _result_knots(f"{name}_knots.npz", "curriculum_stopped_best_knots")
    )


def test_the_gpu_baseline_at_population_4096_is_as_recorded(laikago):
    # Direct CMA-ES on the 0.40 m box at population 4096 on one H100, stopped at generation 70
    # (docs/RESULTS.md): its best, scored by MJX in float32 on the GPU, is a calm stance with the
    # front legs on the box, so float64 C MuJoCo on this CPU gives the same utility and outcome.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_h100_mjx_4096_baseline_0.40m_partial"
    record = _result_json(f"{name}.json")
    assert record["population"] == record["config"]["population"] == 4096
    assert record["generations_run"] == len(record["best_per_generation"]) == 70
    assert record["best_utility_so_far"] == pytest.approx(max(record["best_per_generation"]), abs=1e-4)
    m = fitness.metrics(_result_knots(f"{name}_knots.npz", "baseline_best_knots")[None], 0.40)
    assert float(m.utility[0]) == pytest.approx(record["best_utility_so_far"], rel=0.01)
    assert not bool(m.success[0]) and not record["replay_c_mujoco"]["success"]
    assert float(m.goal_distance[0]) > 1.0 and float(m.max_height[0]) < 0.6


def test_the_warp_run_at_population_4096_seed1_replays_converged_as_recorded(laikago):
    # Seed 1 of the fast preset at population 4096 with Warp on one H100 (docs/RESULTS.md), the first
    # run whose checks replayed in C MuJoCo at the converged default cap: here too, at that cap, its
    # 0 and 0.15 m bests succeed and its 0.05 and 0.10 m bests (Warp's own jumps) fail.
    name = "laikago_h100_warp_4096_fast_from_flat_seed1"
    saved = _result_json(f"{name}_config.json")
    config = mc.CurriculumConfig.from_dict(saved["config"])
    assert (config.population, config.seed, config.fitness_options.mjx_impl) == (4096, 1, "warp")
    assert config.fitness_options.native_iterations == mc.NATIVE_ITERATIONS
    task, _ = _fast_preset_fitness(laikago)
    replay = mc.make_fitness(task, config.num_points, "native", options=config.fitness_options)
    assert replay.task.mj_model.opt.iterations == mc.NATIVE_ITERATIONS
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    stages = record["curriculum"]["stages"]
    assert [s["success"] for s in stages] == [True, True, True, True, False]
    recorded = [s["check"]["replay"] for s in stages[:4]]
    assert [r["success"] for r in recorded] == [True, False, False, True]
    got = []
    for stage, r in zip(stages[:4], recorded, strict=True):
        knots = _result_knots(f"{name}_knots.npz", f"curriculum_stage{stage['index']}_best_knots")
        m = replay.metrics(knots[None], stage["env"]["box_height"])
        got.append(bool(m.success[0]))
        if r["success"] and got[-1]:
            assert float(m.utility[0]) == pytest.approx(r["utility"], rel=0.01)
    _assert_outcomes_as_recorded(got, [r["success"] for r in recorded], name)


def test_taller_boxes_jumps_clear_the_lower_boxes_in_converged_c_mujoco(laikago):
    # benchmarks/results/height_tolerance_laikago_seed3_converged_span0.15_cpu.json (docs/RESULTS.md):
    # seed 3's stage bests for the 0.25 to 0.35 m boxes, scored at the converged default cap, each
    # succeed on the 0.20 m box, where the population-4096 runs stalled; none succeeds 50 mm above
    # its own box. So the 0.20 m box is solvable in this physics and the wall there is the search's.
    record = _result_json("height_tolerance_laikago_seed3_converged_span0.15_cpu.json")
    assert record["fitness_options"]["native_iterations"] == mc.NATIVE_ITERATIONS
    rows = {round(r["height_m"], 4): r for r in record["rows"]}
    task, _ = _fast_preset_fitness(laikago)
    fitness = mc.make_fitness(task, 20, "native", options=mc.FitnessOptions(**record["fitness_options"]))
    name = "laikago_native_fast_preset_from_flat_seed3_knots.npz"
    for stage, height in [(5, 0.25), (6, 0.275), (8, 0.325), (9, 0.35)]:
        row = rows[height]
        at = {round(h, 4): ok for h, ok in zip(row["heights_m"], row["success"], strict=True)}
        assert at[0.2] and not any(ok for h, ok in at.items() if h >= height + 0.05), (height, at)
        knots = _result_knots(name, f"curriculum_stage{stage}_best_knots")
        got = [bool(fitness.metrics(knots[None], h).success[0]) for h in (0.2, height + 0.05)]
        assert got == [True, False], height


def test_the_runs_from_seed3s_converged_jump_stop_in_front_of_the_0375m_box(laikago):
    # From seed 3's 0.325 m jump (docs/RESULTS.md): Warp at population 4096 on one H100 and C MuJoCo
    # at 20 iterations at population 256 on its host both solve 0.325 and 0.35 m at once and then
    # stand in front of the 0.375 m box, forefeet on its edge, a calm end that C MuJoCo on this CPU
    # scores as recorded. The 4096 run's 0.35 m best passes its converged C replay there and here.
    warp = "laikago_h100_warp_4096_from_seed3_0.325m"
    native = "laikago_h100host_native20_256_from_seed3_0.325m"
    task, _ = _fast_preset_fitness(laikago)
    fitness = None
    for name, population in [(warp, 4096), (native, 256)]:
        record = _result_json(f"{name}_metrics.json")
        jsonschema.validate(record, report.METRICS_SCHEMA)
        config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
        assert config.population == population and config.fitness_options.native_iterations == 20
        fitness = fitness or mc.make_fitness(task, 20, "native", options=config.fitness_options)
        stages = record["curriculum"]["stages"]
        assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages[:2]] == [
            (0.325, True, 0),
            (0.35, True, 0),
        ]
        stopped = record["curriculum"]["stopped"]
        last = stages[2] if len(stages) > 2 else stopped
        assert last["env"]["box_height"] == pytest.approx(0.375)
        key = "curriculum_stage2_best_knots" if len(stages) > 2 else "curriculum_stopped_best_knots"
        m = fitness.metrics(_result_knots(f"{name}_knots.npz", key)[None], 0.375)
        assert not bool(m.success[0]) and float(m.final_position[0, 0]) < 0.5  # in front of the box
        assert float(m.utility[0]) == pytest.approx(last["best_utility"], abs=0.1)
    record = _result_json(f"{warp}_metrics.json")["curriculum"]["stages"]
    assert record[1]["check"]["replay"]["success"] and not record[2]["success"]
    m = fitness.metrics(_result_knots(f"{warp}_knots.npz", "curriculum_stage1_best_knots")[None], 0.35)
    assert bool(m.success[0])


def test_population_256_in_converged_c_mujoco_stalls_at_020m_from_the_4096_runs_jump(laikago):
    # From the population-4096 Warp run's seed-1 0.15 m jump, C MuJoCo at 20 iterations at
    # population 256 (the H100 host's cores) did not solve the 0.20 m box in 300 generations and
    # three restarts either: the stall there is not the large population's (docs/RESULTS.md).
    name = "laikago_h100host_native20_256_from_warp_seed1_0.15m"
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
    assert (config.backend, config.population, config.fitness_options.native_iterations) == (
        "native",
        256,
        20,
    )
    stages = record["curriculum"]["stages"]
    assert [s["success"] for s in stages] == [True, False] and stages[1]["generations"] == 300
    task, _ = _fast_preset_fitness(laikago)
    fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
    m = fitness.metrics(_result_knots(f"{name}_knots.npz", "curriculum_stage1_best_knots")[None], 0.2)
    assert not bool(m.success[0])
    assert float(m.utility[0]) == pytest.approx(stages[1]["best_utility"], abs=0.1)


def test_the_cheetah_gpu_baseline_at_population_2048_is_as_recorded(cheetah):
    # The cheetah's fast preset's direct search on one H200 (MJX, population 2048), its whole 780
    # generations over three device calls (docs/RESULTS.md): not solved; its best stands still in
    # front of the box, a calm end that float64 C MuJoCo on this CPU scores as MJX did (and as the
    # run's own C replay on the H200's host did), and it fails the success test.
    name = "cheetah_h200_fast_preset_baseline"
    record = _result_json(f"{name}_metrics.json")
    assert not record["stopped"] and record["curriculum"] is None and record["device"] == "NVIDIA H200"
    run = record["baseline"]
    assert run["backend"] == "mjx" and run["population"] == 2048 and not run["solved"]
    assert run["stopped"] is None and len(run["stages"]) == 1 and run["failed_stage"] == 0
    stage = run["stages"][0]
    assert stage["generations"] == 13 * 60 and not stage["success"]
    assert stage["env"]["box_height"] == pytest.approx(0.6)
    assert not stage["check"]["replay"]["success"] and stage["check"]["perturbed"]["success_rate"] == 0
    curve = _result_knots(f"{name}_knots.npz", "baseline_stage0_best_per_generation")
    assert len(curve) == 780 and float(curve.max()) == pytest.approx(stage["best_utility"], abs=1e-4)
    config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
    assert config.population == 2048 and config.generations == 60 and config.stop_when_solved
    fitness = mc.make_fitness(cheetah, 20, "native", options=config.fitness_options)
    m = fitness.metrics(_result_knots(f"{name}_knots.npz", "baseline_stage0_best_knots")[None], 0.6)
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
    assert float(m.utility[0]) == pytest.approx(stage["check"]["replay"]["utility"], abs=0.01)
    assert not bool(m.success[0])
    assert float(m.goal_distance[0]) > 1.9 and float(m.final_position[0, 0]) < cheetah.box_near_x
    assert float(m.uprightness[0]) > 0.95 and float(m.end_speed[0]) < 0.5


def test_direct_search_at_population_256_on_the_010m_box_is_as_recorded(laikago):
    # Direct CMA-ES at population 256 on the 0.10 m box, the fast preset's budget for a curriculum
    # to 0.10 m (docs/RESULTS.md): solved at generation 1130 of 2700, in its ninth attempt (eight
    # restarts from the home pose); its best, re-scored on its box, is the recorded success.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_direct256_0.10m"
    record = _result_json(f"{name}_metrics.json")
    assert record["curriculum"] is None
    base = record["baseline"]
    assert (base["population"], base["solved"], base["failed_stage"]) == (256, True, None)
    (stage,) = base["stages"]
    assert stage["env"]["box_height"] == 0.1 and stage["restarts"] == 8
    assert stage["generations"] == 1130 and stage["check"]["replay"]["success"]
    assert base["env_steps"] == 1130 * 256 * 2000
    with np.load(RESULTS / f"{name}_knots.npz") as z:
        best = z["baseline_stage0_best_knots"].astype(np.float32)
        assert z["baseline_stage0_best_per_generation"].shape == (1130,)
        assert float(z["baseline_stage0_best_per_generation"].max()) == pytest.approx(stage["best_utility"])
    m = fitness.metrics(best[None], 0.1)
    assert bool(m.success[0]) and float(m.body_contact_time[0]) == 0.0
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
    assert float(m.max_height[0]) > 0.53  # the torso leaps 5 cm and more above its standing 0.48 m


def test_direct_search_at_population_256_on_the_020m_box_is_as_recorded(laikago):
    # The same direct search on the 0.20 m box (docs/RESULTS.md), run to the end of its 3300
    # generations (the preset's curriculum budget to 0.20 m), not solved: its best (the best found,
    # retimed once at the end), re-scored on its box, is the recorded near miss with the forefeet on
    # the box, far from the goal beyond it.
    _, fitness = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native_fast_preset_direct256_0.20m"
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    assert record["curriculum"] is None
    base = record["baseline"]
    assert (base["population"], base["solved"], base["failed_stage"]) == (256, False, 0)
    (stage,) = base["stages"]
    assert stage["env"]["box_height"] == 0.2 and stage["generations"] == 3300
    assert not stage["success"] and not stage["check"]["replay"]["success"]
    retimed = stage["final_retime"]["candidates"] + 1  # the failed best and its retimings, one batch
    assert base["env_steps"] == (3300 * 256 + retimed) * 2000
    with np.load(RESULTS / f"{name}_knots.npz") as z:
        best = z["baseline_stage0_best_knots"].astype(np.float32)
        assert z["baseline_stage0_best_per_generation"].shape == (3300,)
        assert float(z["baseline_stage0_best_per_generation"].max()) == pytest.approx(
            stage["final_retime"]["utility_before"]
        )
    m = fitness.metrics(best[None], 0.20)
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
    assert not bool(m.success[0]) and float(m.goal_distance[0]) > 0.9


@pytest.mark.parametrize("seed, by_its_start, far", [(1, 3, (4, 5, 6, 7, 8)), (2, 2, (5, 6, 7, 8))])
def test_the_paper_regime_seed_curriculum_is_as_recorded(laikago, seed, by_its_start, far):
    # The Laikago in the paper's regime, seeds 1 and 2 (docs/RESULTS.md): population 18, K = 1000,
    # 9 stages, the fast preset's utility with restarts from the stage's start, seed 0's configuration
    # otherwise. Each solved flat ground to 0.15 m (one stage by its retimed start), then failed every
    # box from 0.20 m; each stage's best gives, on its own box, the recorded outcome, and the failed
    # bests in ``far`` end far from the goal (seed 2's failed 0.20 m best ends near it, tilted).
    _, fitness = _fast_preset_fitness(laikago)
    name = f"laikago_cpu_native_paper_regime_seed{seed}_curriculum"
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    config = _result_json(f"{name}_config.json")["config"]
    assert config["seed"] == seed
    assert (config["population"], config["generations"], config["stages"]) == (18, 1000, 9)
    assert config["restart_from"] == "start" and not config["retime_failed"] and config["split_failed"] == 0
    seed1 = _result_json("laikago_cpu_native_paper_regime_seed1_curriculum_config.json")["config"]
    assert {**config, "seed": 1} == seed1  # one configuration for every seed
    from experiments.presets import PRESETS

    fast = PRESETS["fast"]["fitness"][laikago.name]
    assert {k: config["fitness_options"][k] for k in fast} == fast  # the options that scored it here
    cur = record["curriculum"]
    assert (cur["population"], cur["planned_stages"], cur["failed_stage"], cur["solved"]) == (18, 9, 4, False)
    stages = cur["stages"]
    assert [s["env"]["box_height"] for s in stages] == pytest.approx([0.05 * i for i in range(9)])
    assert [s["success"] for s in stages] == [True] * 4 + [False] * 5
    assert stages[by_its_start]["generations"] == 0  # solved by its retimed start
    assert cur["env_steps"] == (sum(s["generations"] for s in stages) * 18 + 8 * 161) * 2000
    failed = _assert_stages_as_recorded(fitness, name, stages)
    assert all(float(failed[i].goal_distance[0]) > 0.5 for i in far)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_paper_regime_seed_baseline_is_as_recorded(laikago, seed):
    # Its baseline: direct CMA-ES on the 0.40 m box for the curriculum's 9 x 1000 generations, the
    # same configuration and seed, not solved; its best, re-scored, stands in front of the box (seed
    # 1) or lies on it, the trunk on the box top (seed 2).
    _, fitness = _fast_preset_fitness(laikago)
    name = f"laikago_cpu_native_paper_regime_seed{seed}_baseline"
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    config = _result_json(f"{name}_config.json")
    curriculum = _result_json(f"laikago_cpu_native_paper_regime_seed{seed}_curriculum_config.json")
    assert config["config"] == curriculum["config"] and config["skip_curriculum"]
    base = record["baseline"]
    assert record["curriculum"] is None and (base["population"], base["solved"]) == (18, False)
    (stage,) = base["stages"]
    assert stage["env"]["box_height"] == 0.4 and stage["generations"] == 9000 and stage["restarts"] > 0
    assert base["env_steps"] == 9000 * 18 * 2000 and not stage["check"]["replay"]["success"]
    with np.load(RESULTS / f"{name}_knots.npz") as z:
        best = z["baseline_stage0_best_knots"].astype(np.float32)
        assert float(z["baseline_stage0_best_per_generation"].max()) == pytest.approx(stage["best_utility"])
    m = fitness.metrics(best[None], 0.40)
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
    assert not bool(m.success[0])
    if seed == 1:
        assert float(m.goal_distance[0]) > 1.0 and float(m.max_height[0]) < 0.6
    else:
        assert float(m.goal_distance[0]) > 0.6 and float(m.max_height[0]) > 0.8
        assert float(m.body_contact_time[0]) > 1.0


def test_height_sweep_drops_boxes_outside_the_task_and_may_have_no_band(native_fitness, short_laikago):
    native_fitness, _ = native_fitness
    home = np.zeros(native_fitness.knot_shape, np.float32)  # the home pose held: never a success
    r = mc.height_sweep(native_fitness, home, 0.0, [-0.02, 0.0, 0.01])
    assert r["offsets_m"] == [0.0, 0.01]
    assert r["success"] == [False, False]
    assert r["band_m"] is None
    top = short_laikago.max_box_height
    r = mc.height_sweep(native_fitness, home, top, [0.0, 0.05])
    assert r["heights_m"] == [top]
    assert mc.height_sweep(native_fitness, home, 0.1, [0.01])["band_m"] is None  # 0 not swept


@pytest.mark.parametrize(
    "knots, height, offsets, match",
    [
        (np.zeros((19, 6)), 0.1, [0.0], r"shape \(20, 6\)"),
        (np.full((20, 6), np.nan), 0.1, [0.0], "finite"),
        (np.zeros((20, 6), np.int32), 0.1, [0.0], "floating"),
        (np.zeros((20, 6)), 0.1, [], "offsets"),
        (np.zeros((20, 6)), 0.1, [[0.0]], "offsets"),
        (np.zeros((20, 6)), 0.1, [np.inf], "offsets"),
        (np.zeros((20, 6)), -0.1, [0.0], "height"),
        (np.zeros((20, 6)), 0.0, [-0.1], "no offset"),
    ],
)
def test_height_sweep_rejects_bad_input(native_fitness, knots, height, offsets, match):
    native_fitness, _ = native_fitness
    with pytest.raises(ValueError, match=match):
        mc.height_sweep(native_fitness, knots, height, offsets)


@pytest.mark.parametrize(
    "population, solved, baseline_seeds",
    [
        (128, [0, 1, 2], [0, 1, 2]),
        (256, [0, 1, 2], [0, 1, 2]),
        (512, [0, 1, 2], [0, 1, 2]),
        (1024, [0, 1], [0, 1, 2]),
    ],
)
def test_the_cheetah_curricula_at_large_populations_are_as_recorded(
    cheetah, population, solved, baseline_seeds
):
    # Three seeds of the cheetah's fast options at populations 128 to 1024 (docs/RESULTS.md): each
    # run's last best, scored again here, has its recorded utility and succeeds exactly where the
    # record says the run solved 0.60 m (at 1024, seed 2 stopped at 0.50 m: at the goal, too fast),
    # and the success table counts what the rows say. At every one of these populations (seeds 0
    # to 2) direct search spent the curriculum's whole budget on the 0.60 m box without solving it.
    name = {256: "time_to_solve_cheetah_native_fast_256x150_mixed_hosts.json"}.get(
        population, f"time_to_solve_cheetah_cpu_native_fast_{population}x150_3seeds.json"
    )
    record = _result_json(name)
    rows = sorted((r for r in record["rows"] if r["run"] == "curriculum"), key=lambda r: r["seed"])
    baselines = [r for r in record["rows"] if r["run"] == "baseline"]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert [r["seed"] for r in rows if r["solved"]] == solved
    assert [r["seed"] for r in baselines] == baseline_seeds
    expected = [("curriculum", 3, len(solved))] + (
        [("baseline", len(baseline_seeds), 0)] if baselines else []
    )
    assert [(t["run"], t["seeds"], t["solved"]) for t in record["success"]] == expected
    assert {t["population"] for t in record["success"]} == {population}
    options = mc.CurriculumConfig.from_dict(rows[0]["config"]).fitness_options
    fitness = mc.make_fitness(cheetah, 20, "native", options=options)
    for row in rows + baselines:
        assert row["population"] == population == row["config"]["population"]
        last = row["stages"][-1]
        assert last["success"] == row["solved"]
        m = fitness.metrics(np.asarray(row["best_knots"], np.float32)[None], last["env"]["box_height"])
        assert bool(m.success[0]) == row["solved"], (row["run"], row["seed"])
        assert float(m.utility[0]) == pytest.approx(row["final_utility"], rel=0.01)
    for row in rows:
        last = row["stages"][-1]
        assert (
            len(row["stages"])
            == row["completed_stages"]
            == (13 if row["solved"] else row["failed_stage"] + 1)
        )
        assert row["solved"] == (last["env"]["box_height"] == pytest.approx(0.6))
    for row in baselines:
        # The same budget as the curriculum's 13 stages of 150 generations, all on the target box.
        assert row["generations_run"] == [13 * 150]
        assert row["stages"][0]["env"]["box_height"] == pytest.approx(0.6)


def test_the_cheetah_curriculum_at_population_4096_on_a_gpu_is_as_recorded(cheetah):
    # Seed 0 of the cheetah's fast options at population 4096 on one H200 (MJX; docs/RESULTS.md):
    # every stage to 0.60 m solved in 115 generations, yet the last best, replayed in float64 C
    # MuJoCo, lands on the box and fails, on the run's host and here alike.
    record = _result_json("time_to_solve_cheetah_h200_mjx_fast_4096x150_partial.json")
    assert record["machine"]["device_kind"] == "NVIDIA H200" and record["options"]["backend"] == "mjx"
    (row,) = record["rows"]
    assert (row["run"], row["population"], row["seed"], row["solved"]) == ("curriculum", 4096, 0, True)
    assert len(row["stages"]) == row["completed_stages"] == 13 and sum(row["generations_run"]) == 115
    assert all(s["success"] for s in row["stages"])
    last = row["stages"][-1]
    assert last["env"]["box_height"] == pytest.approx(0.6)
    replay = last["check"]["replay"]
    assert not replay["success"] and replay["body_contact_time_s"] > 1
    assert [(t["run"], t["seeds"], t["solved"]) for t in record["success"]] == [("curriculum", 1, 1)]
    options = mc.CurriculumConfig.from_dict(row["config"]).fitness_options
    fitness = mc.make_fitness(cheetah, 20, "native", options=options)
    m = fitness.metrics(np.asarray(row["best_knots"], np.float32)[None], 0.6)
    # A failed end is chaotic across CPUs' float paths (``_assert_stages_as_recorded``): check the
    # outcome, on the box and far from the goal, and the utility loosely.
    assert not bool(m.success[0])
    assert float(m.goal_distance[0]) > 1.0 and float(m.body_contact_time[0]) > 0.5
    assert float(m.utility[0]) == pytest.approx(replay["utility"], rel=0.02)


def test_the_cheetah_curriculum_at_population_4096_on_an_h100_is_as_recorded(cheetah):
    # Seeds 1 and 2 of the same setting on one H100 (MJX; docs/RESULTS.md): both solve every stage
    # to 0.60 m in 145 generations; seed 1's last best passes the float64 C replay, seed 2's lands on
    # the box and fails it, on the run's host and here alike.
    record = _result_json("time_to_solve_cheetah_h100_mjx_fast_4096x150_seeds1_2.json")
    assert (
        record["machine"]["device_kind"] == "NVIDIA H100 80GB HBM3" and record["options"]["backend"] == "mjx"
    )
    rows = {row["seed"]: row for row in record["rows"]}
    assert sorted(rows) == [1, 2]
    assert [(t["run"], t["seeds"], t["solved"]) for t in record["success"]] == [("curriculum", 2, 2)]
    outcomes = {}
    for seed, row in rows.items():
        assert (row["run"], row["population"], row["solved"]) == ("curriculum", 4096, True)
        assert len(row["stages"]) == 13 and sum(row["generations_run"]) == 145
        assert all(s["success"] for s in row["stages"])
        options = mc.CurriculumConfig.from_dict(row["config"]).fitness_options
        fitness = mc.make_fitness(cheetah, 20, "native", options=options)
        m = fitness.metrics(np.asarray(row["best_knots"], np.float32)[None], 0.6)
        replay = row["stages"][-1]["check"]["replay"]
        assert bool(m.success[0]) == replay["success"], seed
        outcomes[seed] = (m, replay)
    m, replay = outcomes[1]
    assert float(m.goal_distance[0]) < 0.05 and float(m.utility[0]) == pytest.approx(
        replay["utility"], rel=1e-3
    )
    # A failed end is chaotic across CPUs' float paths: its outcome, on the box and far from the goal.
    m, replay = outcomes[2]
    assert float(m.goal_distance[0]) > 1.0 and float(m.body_contact_time[0]) > 0.5
    assert float(m.utility[0]) == pytest.approx(replay["utility"], rel=0.02)


def test_the_cheetah_runs_with_and_without_the_replay_gate_are_as_recorded(cheetah):
    # docs/RESULTS.md, "Half-cheetah on MJX with and without the replay gate": the fast preset's
    # options on MJX in float32 on the CPU, population 64, seed 0. Without the gate 4 of its 13 stage
    # bests fail in float64 C MuJoCo (the 0.55 m stage solved by the failing 0.50 m jump itself);
    # with it the C replay refused 2 successes and every stage ended on a jump that C MuJoCo passes.
    runs = {}
    for gate in ("gate", "nogate"):
        name = f"cheetah_cpu_mjx_64_fast_options_seed0_{gate}"
        record = _result_json(f"{name}_metrics.json")
        jsonschema.validate(record, report.METRICS_SCHEMA)
        config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
        assert (config.backend, config.population, config.seed, config.replay_gate) == (
            "mjx",
            64,
            0,
            gate == "gate",
        )
        run = record["curriculum"]
        assert run["solved"] and len(run["stages"]) == 13 and all(s["success"] for s in run["stages"])
        runs[gate] = (name, config, run["stages"])
    (gated_name, config, gated), (plain_name, _, plain) = runs["gate"], runs["nogate"]
    assert [s["replay_refusals"] for s in gated] == [0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0]
    assert all(s["replay_refusals"] == 0 for s in plain)
    assert all(s["check"]["replay"]["success"] for s in gated)
    assert [s["index"] for s in plain if not s["check"]["replay"]["success"]] == [2, 6, 10, 11]
    assert plain[11]["generations"] == 0  # moved on from the 0.50 m jump that C MuJoCo fails
    # One seed: the two runs are one run until the gate's first refusal, in the 0.10 m stage.
    for i in (0, 1):
        np.testing.assert_array_equal(
            _result_knots(f"{gated_name}_knots.npz", f"curriculum_stage{i}_best_knots"),
            _result_knots(f"{plain_name}_knots.npz", f"curriculum_stage{i}_best_knots"),
        )
    assert plain[2]["generations"] < gated[2]["generations"]
    # The C replays, here: as the runs' checks recorded them (chaos across CPUs: FLIPS_ALLOWED).
    native = mc.make_fitness(cheetah, config.num_points, "native", options=config.fitness_options)
    for name, stages in ((gated_name, gated), (plain_name, plain)):
        got = []
        for s in stages:
            knots = _result_knots(f"{name}_knots.npz", f"curriculum_stage{s['index']}_best_knots")
            got.append(bool(native.metrics(knots[None], s["env"]["box_height"]).success[0]))
        _assert_outcomes_as_recorded(got, [s["check"]["replay"]["success"] for s in stages], name)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_cheetah_paper_regime_seeds_are_as_recorded(cheetah, seed):
    # The cheetah in the paper's regime, seeds 1 and 2 (docs/RESULTS.md, "Half-cheetah, settled
    # test, paper regime"): population 18, 13 stages of 1000 generations, seed 0's command. Each
    # curriculum solved the 0.60 m box (seed 2's first four stages ended at the goal too fast, and
    # it went on); each baseline, 13,000 generations on the 0.60 m box, leans on the box, 2 m short.
    name = f"cheetah_cpu_native_paper_regime_seed{seed}"
    configs = {p: _result_json(f"{name}_{p}_config.json") for p in ("curriculum", "baseline")}
    assert configs["curriculum"]["config"] == configs["baseline"]["config"]
    assert configs["curriculum"]["skip_baseline"] and configs["baseline"]["skip_curriculum"]
    other = _result_json(f"cheetah_cpu_native_paper_regime_seed{3 - seed}_curriculum_config.json")
    assert {**other["config"], "seed": seed} == configs["curriculum"]["config"]  # one configuration
    config = mc.CurriculumConfig.from_dict(configs["curriculum"]["config"])
    assert (config.seed, config.generations, config.sigma, config.backend) == (seed, 1000, 0.1, "native")
    assert config.continue_on_failure and not config.stop_when_solved
    assert config.fitness_options.settle_weight == 20.0
    fitness = mc.make_fitness(cheetah, config.num_points, "native", options=config.fitness_options)

    record = _result_json(f"{name}_curriculum_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    cur = record["curriculum"]
    assert (cur["population"], cur["planned_stages"], cur["solved"]) == (18, 13, True)
    stages = cur["stages"]
    assert [s["env"]["box_height"] for s in stages] == pytest.approx([0.05 * i for i in range(13)])
    assert all(s["generations"] == 1000 for s in stages)
    assert cur["env_steps"] == 13 * 1000 * 18 * 600
    recorded = [True] * 13 if seed == 1 else [False] * 4 + [True] * 9
    assert [s["success"] for s in stages] == recorded
    # Every success is one that float64 C MuJoCo replays; seed 2's failures end at the goal, moving.
    assert all(s["check"]["replay"]["success"] == s["success"] for s in stages)
    for s in stages[: recorded.index(True)]:
        assert s["goal_distance"] < 0.05 and s["end_speed"] > 0.5
    _assert_stages_as_recorded(fitness, f"{name}_curriculum", stages)

    record = _result_json(f"{name}_baseline_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    base = record["baseline"]
    assert record["curriculum"] is None and (base["population"], base["solved"]) == (18, False)
    (stage,) = base["stages"]
    assert stage["env"]["box_height"] == pytest.approx(0.6) and stage["generations"] == 13000
    assert base["env_steps"] == 13000 * 18 * 600 and not stage["check"]["replay"]["success"]
    curve = _result_knots(f"{name}_baseline_knots.npz", "baseline_stage0_best_per_generation")
    assert len(curve) == 13000 and float(curve.max()) == pytest.approx(stage["best_utility"], abs=1e-4)
    m = fitness.metrics(_result_knots(f"{name}_baseline_knots.npz", "baseline_stage0_best_knots")[None], 0.6)
    assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
    assert not bool(m.success[0]) and float(m.goal_distance[0]) > 1.9
    assert float(m.final_position[0, 0]) < cheetah.box_near_x and float(m.body_contact_time[0]) > 0.1


# Direct CMA-ES on lower boxes, the cheetah at population 128 (docs/RESULTS.md, "Half-cheetah:
# where direct search breaks"): box height m -> solved, for seeds 0, 1 and 2.
DIRECT_128 = {
    0.05: (True, True, True),
    0.10: (False, False, True),
    0.20: (False, False, False),
    0.40: (False, False, False),
}


def test_the_cheetahs_direct_search_on_lower_boxes_is_as_recorded(cheetah):
    # Each box's direct search had the budget that the curriculum's stages up to it get (150
    # generations a stage) and stopped once solved; one configuration for all, the fast preset's
    # options at population 128. Each best, scored again here, has its recorded outcome; the curriculum
    # at this population (three seeds) reached the 0.20 m box well within that box's direct budget.
    got, recorded, first, fitness = [], [], None, None
    for height, outcomes in DIRECT_128.items():
        stages = round(height / 0.05) + 1
        for seed, solved in enumerate(outcomes):
            name = f"cheetah_cpu_native_direct128_{height:.2f}m_seed{seed}"
            record = _result_json(f"{name}_metrics.json")
            jsonschema.validate(record, report.METRICS_SCHEMA)
            saved = _result_json(f"{name}_config.json")
            assert saved["skip_curriculum"] and record["curriculum"] is None
            config = saved["config"]
            assert config["heights"] == pytest.approx([0.05 * i for i in range(stages)])
            assert (config["population"], config["generations"], config["seed"]) == (128, 150, seed)
            assert config["stop_when_solved"] and config["backend"] == "native"
            rest = {k: v for k, v in config.items() if k not in ("heights", "seed")}
            first = first or rest
            assert rest == first  # one configuration
            base = record["baseline"]
            (stage,) = base["stages"]
            assert stage["env"]["box_height"] == pytest.approx(height)
            assert base["solved"] == stage["success"] == solved
            budget = 150 * stages
            assert stage["generations"] < budget if solved else stage["generations"] == budget
            assert base["env_steps"] == stage["generations"] * 128 * 600
            if fitness is None:  # one configuration: one fitness scores every run
                options = mc.CurriculumConfig.from_dict(config).fitness_options
                fitness = mc.make_fitness(cheetah, 20, "native", options=options)
            knots = _result_knots(f"{name}_knots.npz", "baseline_stage0_best_knots")
            m = fitness.metrics(knots[None], height)
            got.append(bool(m.success[0]))
            recorded.append(solved)
            if solved and got[-1]:
                assert float(m.utility[0]) == pytest.approx(stage["best_utility"], rel=0.01)
            if not solved and height <= 0.2 and stage["goal_distance"] < 0.1:
                assert stage["end_speed"] > 2.5  # at the goal at t = T, still lunging
    _assert_outcomes_as_recorded(got, recorded, "direct search at population 128")
    curricula = _result_json("time_to_solve_cheetah_cpu_native_fast_128x150_3seeds.json")["rows"]
    to_020 = [sum(r["generations_run"][:5]) for r in curricula if r["run"] == "curriculum"]
    assert len(to_020) == 3 and max(to_020) <= 300 < 150 * 5


def test_the_independent_action_map_stops_in_front_of_the_0375m_box_too(laikago):
    # From the mirrored runs' 0.35 m jumps carried to the 12-D map, Warp at population 4096 on one
    # H100 and C MuJoCo at 20 iterations at population 256 on its host did not solve the 0.375 m box
    # in 300 generations either (docs/RESULTS.md): each best stands in front of the box, a calm end
    # that C MuJoCo on this CPU scores as recorded, and the search moved the legs apart from their
    # mirror images, so the map's freedom was used.
    task, _ = _fast_preset_fitness(laikago)
    task, lift = mc.tasks.with_action_map(task, "independent")
    fitness = None
    for name, population, start in [
        ("laikago_h100_warp_4096_independent_from_0.35m", 4096, "laikago_h100_warp_4096_from_seed3_0.325m"),
        (
            "laikago_h100host_native20_256_independent_from_0.35m",
            256,
            "laikago_h100host_native20_256_from_seed3_0.325m",
        ),
    ]:
        record = _result_json(f"{name}_metrics.json")
        jsonschema.validate(record, report.METRICS_SCHEMA)
        saved = _result_json(f"{name}_config.json")
        config = mc.CurriculumConfig.from_dict(saved["config"])
        assert saved["action_map"] == "independent"
        assert config.population == population and config.fitness_options.native_iterations == 20
        # The start is the mirrored run's 0.35 m jump, carried over exactly.
        mirrored = _result_knots(f"{start}_knots.npz", "curriculum_stage1_best_knots")
        np.testing.assert_allclose(np.asarray(saved["initial_knots"]), mirrored @ lift.T, atol=1e-6)
        stages = record["curriculum"]["stages"]
        assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages] == [
            (0.35, True, 0),
            (0.375, False, 300),
        ]
        assert record["curriculum"]["stopped"]["env"]["box_height"] == pytest.approx(0.3625)
        fitness = fitness or mc.make_fitness(task, 20, "native", options=config.fitness_options)
        knots = _result_knots(f"{name}_knots.npz", "curriculum_stage1_best_knots")
        m = fitness.metrics(knots[None], 0.375)
        assert not bool(m.success[0]) and float(m.final_position[0, 0]) < 0.4  # before the box's face
        assert float(m.utility[0]) == pytest.approx(stages[1]["best_utility"], abs=0.1)
        move = knots - _result_knots(f"{name}_knots.npz", "curriculum_stage0_best_knots")
        mirrored_part = laikago.mirror @ np.linalg.pinv(laikago.mirror)  # projection onto the 6-D map's
        unmirrored = move - move @ mirrored_part.T
        assert 0.15 < np.linalg.norm(unmirrored) / np.linalg.norm(move) < 0.5


def test_population_64_gets_over_the_0375m_box_with_or_without_the_stage_start_retime(laikago):
    # The Warp run's retimed 0.375 m start stands in front of the box, and so do all 512 draws around
    # it (benchmarks/results/neighbourhood_*), and the searches at populations 256 and 4096 stayed
    # there. At population 64, C MuJoCo at 20 on the 2-core CPU, from the 0.35 m jump, three searches
    # (no retime, seeds 0 and 1; retimed, seed 0, whose own start also ends in front of the box) did
    # not solve the box in 300 generations either, but each best reaches its far edge, hind feet on
    # the box and forefeet on the floor beyond, about 0.5 m from the goal (docs/RESULTS.md).
    task, _ = _fast_preset_fitness(laikago)
    fitness = None
    for name, retime in [
        ("laikago_cpu_native20_64_noretime_from_warp_0.35m", 0),
        ("laikago_cpu_native20_64_noretime_from_warp_0.35m_seed1", 0),
        ("laikago_cpu_native20_64_retimed_from_warp_0.35m", 5),
    ]:
        record = _result_json(f"{name}_metrics.json")
        jsonschema.validate(record, report.METRICS_SCHEMA)
        config = mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])
        assert (config.retime, config.population, config.fitness_options.native_iterations) == (
            retime,
            64,
            20,
        )
        stages = record["curriculum"]["stages"]
        assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages] == [
            (0.35, True, 0),
            (0.375, False, 300),
        ]
        fitness = fitness or mc.make_fitness(task, 20, "native", options=config.fitness_options)
        knots = _result_knots(f"{name}_knots.npz", "curriculum_stage1_best_knots")
        m = fitness.metrics(knots[None], 0.375)
        assert not bool(m.success[0])
        assert float(m.utility[0]) == pytest.approx(stages[1]["best_utility"], abs=0.01)
        assert float(m.final_position[0, 0]) > task.box_far_x - 0.02  # at the far edge, not in front
        assert float(m.end_box_gap[0]) < 1e-3  # still touching the box
        # Far above the large populations' bests at 0.375 m (-57.07 to -60.37, the runs above).
        assert stages[1]["best_utility"] > -36
        if retime:
            start = _result_knots(f"{name}_knots.npz", "curriculum_stage1_initial_knots")
            assert float(fitness.metrics(start[None], 0.375).final_position[0, 0]) < task.box_near_x


def _recorded_run(name):
    """A recorded run's metrics (checked against the schema) and its config."""
    record = _result_json(f"{name}_metrics.json")
    jsonschema.validate(record, report.METRICS_SCHEMA)
    return record, mc.CurriculumConfig.from_dict(_result_json(f"{name}_config.json")["config"])


def test_population_64_solves_the_0375m_box_from_the_035m_jump(laikago):
    # A fourth search of the kind above (population 64, C MuJoCo at 20, 2-core CPU, no retime), seed
    # 2, solved the 0.375 m box in 170 generations and 2 restarts: the robot vaults the box, its hind
    # feet touch down on the top, and it stands beyond it at the goal (docs/RESULTS.md). The first
    # jump over 0.35 m that holds in converged physics; its end speed is close to the settle test's.
    task, _ = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native20_64_noretime_from_warp_0.35m_seed2"
    record, config = _recorded_run(name)
    assert (config.retime, config.population, config.seed) == (0, 64, 2)
    assert config.fitness_options.native_iterations == 20
    stages = record["curriculum"]["stages"]
    assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages] == [
        (0.35, True, 0),
        (0.375, True, 170),
    ]
    assert record["curriculum"]["solved"] and stages[1]["check"]["replay"]["success"]
    fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
    start = _result_knots(f"{name}_knots.npz", "curriculum_stage1_initial_knots")
    np.testing.assert_array_equal(
        start,
        _result_knots("laikago_h100_warp_4096_from_seed3_0.325m_knots.npz", "curriculum_stage1_best_knots"),
    )
    knots = _result_knots(f"{name}_knots.npz", "curriculum_stage1_best_knots")
    m = fitness.metrics(knots[None], 0.375)
    assert bool(m.success[0]) and float(m.body_contact_time[0]) == 0.0
    assert float(m.utility[0]) == pytest.approx(stages[1]["best_utility"], abs=0.01)
    assert float(m.final_position[0, 0]) > task.box_far_x + 0.5 and float(m.goal_distance[0]) < 0.15
    assert float(m.max_height[0]) > 0.375 + 0.25  # the trunk passes well above the box
    assert laikago.settle_speed - 0.03 < float(m.end_speed[0]) <= laikago.settle_speed
    # The 0.35 m jump it started from crashes into this box and ends on it upside down.
    crash = fitness.metrics(start[None], 0.375)
    assert not bool(crash.success[0]) and float(crash.uprightness[0]) < 0.0


def test_population_64_from_the_0375m_jump_reaches_the_040m_goal_too_fast(laikago):
    # From that 0.375 m jump, population 64 (C MuJoCo at 20, 2-core CPU, no retime, seed 4) did not
    # solve the 0.40 m box in 300 generations and 3 restarts, but its best vaults the box and reaches
    # the goal, upright and clear of the box: it fails on the end speed alone (docs/RESULTS.md).
    task, _ = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native20_64_noretime_from_0.375m_seed4"
    record, config = _recorded_run(name)
    assert (config.retime, config.population, config.seed, config.fitness_options.native_iterations) == (
        0,
        64,
        4,
        20,
    )
    start = _result_knots(f"{name}_knots.npz", "curriculum_stage0_initial_knots")
    np.testing.assert_array_equal(
        start,
        _result_knots(
            "laikago_cpu_native20_64_noretime_from_warp_0.35m_seed2_knots.npz", "curriculum_stage1_best_knots"
        ),
    )
    stages = record["curriculum"]["stages"]
    assert [(s["env"]["box_height"], s["success"], s["generations"]) for s in stages] == [
        (0.375, True, 0),
        (0.40, False, 300),
    ]
    fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
    m = fitness.metrics(_result_knots(f"{name}_knots.npz", "curriculum_stage1_best_knots")[None], 0.40)
    assert not bool(m.success[0])
    assert float(m.utility[0]) == pytest.approx(stages[1]["best_utility"], abs=0.01)
    assert float(m.goal_distance[0]) < task.success_radius and float(m.final_position[0, 0]) > task.box_far_x
    assert float(m.uprightness[0]) > 0.99 and float(m.body_contact_time[0]) == 0.0
    assert float(m.end_box_gap[0]) > 0.2 and float(m.max_height[0]) > 0.40 + 0.25
    assert float(m.end_speed[0]) > task.settle_speed  # the one test it fails
    assert bool(task.is_success(m.final_qpos[0]))  # the end state alone passes


def test_the_stage_start_retime_of_the_040m_near_miss_solves_the_040m_box(laikago):
    # Started from that near miss with the fast preset's stage-start retime (population 64, C MuJoCo
    # at 20, 2-core CPU, seed 5), the best of the retime's 160 shifts of its knots solves the 0.40 m
    # box before the first generation: it stands at the goal, slow and clear of the box. So the chain
    # of stage bests, each started from the one before, reaches 0.40 m in converged physics.
    task, _ = _fast_preset_fitness(laikago)
    name = "laikago_cpu_native20_64_retimed_from_0.40m_near_miss"
    record, config = _recorded_run(name)
    assert (config.retime, config.population, config.fitness_options.native_iterations) == (5, 64, 20)
    near_miss = "laikago_cpu_native20_64_noretime_from_0.375m_seed4"
    # The stage's start is the near miss retimed: its knots from index 6 on moved, those before kept.
    start = _result_knots(f"{near_miss}_knots.npz", "curriculum_stage1_best_knots")
    retimed = _result_knots(f"{name}_knots.npz", "curriculum_stage0_initial_knots")
    np.testing.assert_array_equal(retimed[:6], start[:6])
    assert not np.allclose(retimed[6:], start[6:])
    (stage,) = record["curriculum"]["stages"]
    assert (stage["env"]["box_height"], stage["success"], stage["generations"]) == (0.40, True, 0)
    assert record["curriculum"]["solved"] and stage["check"]["replay"]["success"]
    retime = stage["retime"]
    assert retime["candidates"] == 160 and retime["shift"] == {
        "direction": "advance",
        "index": 6,
        "length": 3,
    }
    near = _result_json(f"{near_miss}_metrics.json")["curriculum"]["stages"][1]
    assert retime["utility_before"] == pytest.approx(near["best_utility"], abs=1e-6)
    fitness = mc.make_fitness(task, 20, "native", options=config.fitness_options)
    best = _result_knots(f"{name}_knots.npz", "curriculum_stage0_best_knots")
    np.testing.assert_array_equal(best, retimed)  # solved by its start, no generation run
    m = fitness.metrics(best[None], 0.40)
    assert bool(m.success[0]) and float(m.utility[0]) == pytest.approx(stage["best_utility"], abs=0.01)
    assert float(m.goal_distance[0]) < 0.1 and float(m.end_speed[0]) < 0.5 * task.settle_speed
    assert float(m.body_contact_time[0]) == 0.0 and float(m.end_box_gap[0]) > 0.05
    assert float(m.max_height[0]) > 0.40 + 0.25  # over the box, not through it
    assert not bool(fitness.metrics(start[None], 0.40).success[0])  # the unshifted knots fail
