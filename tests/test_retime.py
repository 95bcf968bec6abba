"""Retimed warm starts: the candidates against their definition, and the curriculum's use of them."""

import dataclasses

import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum.retime import Shift, candidates, num_candidates


@pytest.fixture
def knots():
    # Row r holds r everywhere: a candidate's rows name the original knots it is made of.
    return np.repeat(np.arange(20, dtype=np.float32)[:, None], 6, 1)


def test_candidates_match_their_definition(knots):
    stack, shifts = candidates(knots, 3)
    assert stack.shape == (len(shifts), 20, 6) and stack.dtype == knots.dtype
    assert len(shifts) == num_candidates(20, 3) == sum(2 * (19 - length) for length in (1, 2, 3))
    assert len(set(shifts)) == len(shifts)
    for c, (direction, i, length) in zip(stack, shifts, strict=True):
        order = list(c[:, 0].astype(int))
        if direction == "advance":  # knots i .. i+L-1 removed, the last held L more intervals
            assert order == list(range(i)) + list(range(i + length, 20)) + [19] * length
        else:  # knot i held L more intervals, the last L dropped
            assert order == list(range(i + 1)) + [i] * length + list(range(i + 1, 20 - length))
        assert order[0] == 0  # the motion's start is kept
    # An advance by 2 at knot 5 by hand.
    c = stack[shifts.index(Shift("advance", 5, 2))]
    np.testing.assert_array_equal(
        c[:, 0], [0, 1, 2, 3, 4, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 19, 19]
    )
    c = stack[shifts.index(Shift("delay", 5, 2))]
    np.testing.assert_array_equal(
        c[:, 0], [0, 1, 2, 3, 4, 5, 5, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]
    )


def test_no_shift_and_bad_input(knots):
    stack, shifts = candidates(knots, 0)
    assert stack.shape == (0, 20, 6) and shifts == []
    # The longest shift (18 of 20 knots) has one advance and one delay: the first and last knots kept.
    assert num_candidates(20, 18) - num_candidates(20, 17) == 2
    with pytest.raises(ValueError, match="max_shift must be at most"):
        candidates(knots, 19)
    with pytest.raises(ValueError, match="max_shift must be an integer"):
        candidates(knots, -1)
    with pytest.raises(ValueError, match="shape"):
        candidates(knots[0], 1)


@pytest.mark.parametrize("value", [-1, 2.5, True, 19])
def test_config_validation(value):
    with pytest.raises(ValueError, match="retime"):
        mc.CurriculumConfig(retime=value)


def test_curriculum_starts_each_stage_at_the_best_retiming(short_cheetah):
    start = np.random.default_rng(0).normal(0.0, 0.3, (20, 6)).astype(np.float32)
    config = mc.CurriculumConfig(
        heights=(0.0, 0.05),
        generations=2,
        population=8,
        backend="native",
        seed=3,
        retime=2,
        continue_on_failure=True,
    )
    r = mc.run_curriculum(short_cheetah, config, initial_knots=start)
    fitness = mc.make_fitness(short_cheetah, 20, "native")
    for s in r.stages:
        warm = start if s.index == 0 else r.stages[s.index - 1].best_knots
        stack, shifts = candidates(warm, 2)
        scores = np.asarray(fitness(np.concatenate([warm[None], stack]), s.env["box_height"]))
        info = s.retime
        assert info["candidates"] == len(shifts) == 70
        assert info["utility_before"] == pytest.approx(scores[0], abs=1e-4)
        assert info["utility_after"] == pytest.approx(scores.max(), abs=1e-4)
        chosen = warm if info["shift"] is None else stack[shifts.index(Shift(**info["shift"]))]
        np.testing.assert_array_equal(s.initial_knots, chosen)
        assert s.initial_utility == pytest.approx(scores.max(), abs=1e-4)
        assert s.wall_time >= info["time_s"] > 0  # the batch is part of the stage's time
        assert s.summary()["retime"] == info
        assert mc.StageResult.from_json(s.to_json()).retime == info
    assert any(s.retime["shift"] is not None for s in r.stages)  # the test exercises a retiming
    # The candidates' rollouts are part of the run's cost.
    per_rollout = short_cheetah.num_steps * short_cheetah.n_substeps
    assert r.env_steps == (2 * 2 * 8 + 2 * 71) * per_rollout


def test_nothing_to_retime_from_the_home_pose(short_cheetah):
    config = mc.CurriculumConfig(heights=(0.0,), generations=1, population=4, backend="native", retime=3)
    for r in (mc.run_curriculum(short_cheetah, config), mc.run_baseline(short_cheetah, config)):
        assert r.stages[0].retime is None
        np.testing.assert_array_equal(r.stages[0].initial_knots, 0.0)
    off = mc.run_curriculum(short_cheetah, dataclasses.replace(config, retime=0))
    assert off.stages[0].retime is None


def test_run_folders_from_before_the_option_still_resume(short_cheetah, tmp_path, monkeypatch):
    # A checkpoint written by a config that had no retime or speed_penalty fields (as before they
    # existed) is the same run as one with both off, and not the same as one with retiming on.
    config = mc.CurriculumConfig(heights=(0.0, 0.05), generations=2, population=4, backend="native")
    to_dict = mc.CurriculumConfig.to_dict

    def old_to_dict(self):
        d = to_dict(self)
        del d["retime"], d["fitness_options"]["speed_penalty"]
        return d

    with monkeypatch.context() as m:
        m.setattr(mc.CurriculumConfig, "to_dict", old_to_dict)
        first = mc.run_curriculum(short_cheetah, config, checkpoint_dir=tmp_path / "c")
    # Restored from the finished checkpoint, not run again (a mismatch would raise).
    generations_run = []
    again = mc.run_curriculum(
        short_cheetah, config, checkpoint_dir=tmp_path / "c", progress=generations_run.append
    )
    assert generations_run == []
    assert [s.best_utility for s in again.stages] == [s.best_utility for s in first.stages]
    with pytest.raises(mc.checkpoint.CheckpointMismatchError):
        mc.run_curriculum(short_cheetah, dataclasses.replace(config, retime=1), checkpoint_dir=tmp_path / "c")


def test_retiming_choice_prefers_a_success_then_a_higher_score():
    from mjx_curriculum.curriculum import _retiming_choice

    scores = np.array([-10.0, -5.0, -8.0, -20.0])
    assert _retiming_choice(scores, np.array([False, False, False, False])) == 1  # higher: kept
    assert _retiming_choice(scores, np.array([False, False, True, True])) == 2  # success first
    assert _retiming_choice(np.array([-1.0, -5.0, -8.0]), np.zeros(3, bool)) == 0  # none beats it
    assert _retiming_choice(np.array([-1.0, -np.inf, -8.0]), np.array([False, False, True])) == 2


@pytest.mark.parametrize("value", [1, "yes", None])
def test_retime_failed_must_be_a_bool(value):
    with pytest.raises(ValueError, match="retime_failed"):
        mc.CurriculumConfig(retime=2, retime_failed=value)


def test_a_failed_stage_retimes_its_best_before_it_is_scored(short_cheetah):
    import jsonschema

    from mjx_curriculum import report

    start = np.random.default_rng(1).normal(0.0, 0.3, (20, 6)).astype(np.float32)
    config = mc.CurriculumConfig(
        heights=(0.05,), generations=2, population=8, backend="native", seed=4, retime=2, retime_failed=True
    )
    fitness = mc.make_fitness(short_cheetah, 20, "native")
    for run, kwargs in ((mc.run_curriculum, {"initial_knots": start}), (mc.run_baseline, {})):
        r = run(short_cheetah, config, **kwargs)
        plain = run(short_cheetah, dataclasses.replace(config, retime_failed=False), **kwargs)
        s, p = r.stages[0], plain.stages[0]
        assert not p.success and p.final_retime is None  # 0.1 s episodes never reach the goal
        info = s.final_retime
        stack, shifts = candidates(p.best_knots, 2)
        batch = np.concatenate([p.best_knots[None], stack])
        scores = np.asarray(fitness(batch, s.env["box_height"]))
        assert info["candidates"] == len(shifts) == 70
        assert info["utility_before"] == pytest.approx(p.best_utility, abs=1e-4)
        assert info["utility_after"] == pytest.approx(scores.max(), abs=1e-4)
        assert info["shift"] is not None and not info["success"]  # the highest retiming scored higher
        np.testing.assert_array_equal(s.best_knots, stack[shifts.index(Shift(**info["shift"]))])
        assert s.best_utility == pytest.approx(info["utility_after"], abs=1e-4)
        assert s.generations == p.generations  # no extra generations, one extra batch
        assert r.env_steps == plain.env_steps + 71 * short_cheetah.num_steps * short_cheetah.n_substeps
        jsonschema.validate(report.json_safe(s.summary()), report._STAGE)
        assert mc.StageResult.from_json(s.to_json()).final_retime == info


def test_a_failed_robust_stage_ranks_retimings_by_its_objective(short_cheetah):
    options = mc.FitnessOptions(episodes=2, height_noise=0.01)
    config = mc.CurriculumConfig(
        heights=(0.05,),
        generations=2,
        population=8,
        backend="native",
        seed=4,
        retime=2,
        retime_failed=True,
        fitness_options=options,
    )
    start = np.random.default_rng(1).normal(0.0, 0.3, (20, 6)).astype(np.float32)
    r = mc.run_curriculum(short_cheetah, config, initial_knots=start)
    plain = mc.run_curriculum(
        short_cheetah, dataclasses.replace(config, retime_failed=False), initial_knots=start
    )
    s, p = r.stages[0], plain.stages[0]
    info = s.final_retime
    assert info["candidates"] == 70 and not p.success
    assert info["utility_after"] >= info["utility_before"]
    # 71 rollouts of 2 episodes for the objective and 71 nominal ones for the success test.
    per_rollout = short_cheetah.num_steps * short_cheetah.n_substeps
    assert r.env_steps == plain.env_steps + (71 * 2 + 71) * per_rollout
