"""Gradient refinement: definitions, the guard, and the curriculum option."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import jsonschema
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import refine, report

# 8 cheetah control steps and 5 knots keep the reverse-mode compile CPU-sized.
TINY_T = 0.04
N = 5


@pytest.fixture(scope="module")
def tiny(cheetah):
    return dataclasses.replace(cheetah, duration=TINY_T)


@pytest.fixture(scope="module")
def knots(tiny):
    return 0.2 * jax.random.normal(jax.random.PRNGKey(4), (N, tiny.action_dim))


def test_smoothness_is_the_squared_knot_differences():
    k = np.random.default_rng(0).normal(size=(3, 7, 4))
    expected = [sum(np.sum((k[b, i + 1] - k[b, i]) ** 2) for i in range(6)) for b in range(3)]
    np.testing.assert_allclose(refine.smoothness(jnp.asarray(k)), expected, rtol=1e-5)
    assert float(refine.smoothness(jnp.ones((7, 4)))) == 0.0


def test_gradients_finite_and_the_guard_never_loses(tiny, knots):
    # The real surrogate (MJX, one solver iteration, gradient cut every 2 steps) scored by the C rollout.
    config = mc.RefineConfig(steps=4, learning_rate=0.05, smoothness_weight=0.1, gradient_window=2)
    scoring = mc.make_fitness(tiny, N, "native")
    trace = jax.jit(mc.make_refiner(tiny, N, config, scoring=scoring))(knots, mc.EnvParams.of(0.0))
    assert bool(trace.finite)
    norms = np.asarray(trace.grad_norms)
    assert norms.shape == (4,) and np.all(np.isfinite(norms)) and np.all(norms > 0)
    # The returned knots are the best-scoring of the input and every iterate, by the objective's definition.
    assert float(trace.score) == pytest.approx(max(float(trace.initial_score), np.max(trace.scores)))
    s = float(refine.smoothness(trace.knots))
    assert float(trace.smoothness) == pytest.approx(s, rel=1e-5)
    assert float(trace.score) == pytest.approx(float(trace.utility) - 0.1 * s, rel=1e-5, abs=1e-4)
    assert bool(trace.improved) == (float(trace.score) > float(trace.initial_score))
    u = float(scoring(trace.knots[None])[0])
    assert float(trace.utility) == pytest.approx(u, abs=1e-4)


class _Quadratic:
    """An analytic stand-in for a fitness: utility ``sign * -||k - target||^2``, optimum at ``target``."""

    def __init__(self, target, sign=1.0, nan_gradient=False):
        self.target, self.sign, self.nan_gradient = target, sign, nan_gradient

    def metrics(self, knots, env):
        utility = -self.sign * jnp.sum(jnp.square(knots - self.target), axis=(1, 2))
        if self.nan_gradient:  # value unchanged, gradient NaN: 0 * d sqrt(x) at x = 0
            utility = utility + 0.0 * jnp.sqrt(0.0 * jnp.sum(knots))
        return mc.Metrics(*([utility] + [None] * (len(mc.Metrics._fields) - 1)))


TARGET = jnp.linspace(-0.5, 0.5, N * 6).reshape(N, 6)


def _refine_quadratic(tiny, config, surrogate):
    refiner = mc.make_refiner(tiny, N, config, scoring=_Quadratic(TARGET), surrogate=surrogate)
    return jax.jit(refiner)(jnp.zeros((N, 6)), mc.EnvParams.of(0.0))


def test_adam_reaches_a_known_optimum(tiny):
    trace = _refine_quadratic(tiny, mc.RefineConfig(steps=300, learning_rate=0.02), _Quadratic(TARGET))
    assert float(trace.initial_score) == pytest.approx(-float(jnp.sum(TARGET**2)), rel=1e-5)
    np.testing.assert_allclose(np.asarray(trace.knots), np.asarray(TARGET), atol=2e-2)
    assert bool(trace.improved) and float(trace.score) > -1e-2


def test_guard_keeps_the_input_when_every_step_is_worse(tiny):
    # The surrogate's gradient points away from the scoring optimum: no iterate may replace the input.
    trace = _refine_quadratic(tiny, mc.RefineConfig(steps=5), _Quadratic(TARGET, sign=-1.0))
    assert np.all(np.asarray(trace.scores) < float(trace.initial_score))
    assert not bool(trace.improved)
    np.testing.assert_array_equal(np.asarray(trace.knots), np.zeros((N, 6)))
    assert float(trace.score) == float(trace.initial_score)


def test_non_finite_gradient_stops_at_the_input(tiny):
    trace = _refine_quadratic(tiny, mc.RefineConfig(steps=3), _Quadratic(TARGET, nan_gradient=True))
    assert not bool(trace.finite) and not bool(trace.improved)
    assert np.all(np.isnan(np.asarray(trace.grad_norms)))
    np.testing.assert_array_equal(np.asarray(trace.knots), np.zeros((N, 6)))


def test_forward_mode_gradient_equals_reverse_mode(tiny, knots):
    # Same physics (one solver iteration) for both: the two modes must give the same gradient.
    options = mc.FitnessOptions(iterations=1)
    scoring = _Quadratic(TARGET)  # not under test here; an analytic one keeps the compile small
    traces = [
        jax.jit(mc.make_refiner(tiny, N, mc.RefineConfig(steps=1, mode=mode), options, scoring=scoring))(
            knots, mc.EnvParams.of(0.0)
        )
        for mode in ("reverse", "forward")
    ]
    np.testing.assert_allclose(traces[1].grad_norms, traces[0].grad_norms, rtol=1e-3)
    np.testing.assert_allclose(traces[1].surrogate, traces[0].surrogate, rtol=1e-6)
    np.testing.assert_allclose(traces[1].knots, traces[0].knots, atol=1e-6)


def test_gradient_window_leaves_values_unchanged(tiny, knots):
    full = mc.make_fitness(tiny, N, "mjx", iterations=1)
    cut = mc.make_fitness(tiny, N, "mjx", iterations=1, gradient_window=2)
    k = knots[None]
    np.testing.assert_array_equal(np.asarray(jax.jit(full)(k)), np.asarray(jax.jit(cut)(k)))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"steps": 0}, "steps"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"max_grad_norm": 0.0}, "max_grad_norm"),
        ({"smoothness_weight": -0.1}, "smoothness_weight"),
        ({"optimizer": "lbfgs"}, "optimizer"),
        ({"gradient_window": 0}, "gradient_window"),
        ({"mode": "adjoint"}, "mode"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mc.RefineConfig(**kwargs)


def test_robust_fitness_is_refused():
    with pytest.raises(ValueError, match="nominal"):
        mc.CurriculumConfig(refine=mc.RefineConfig(), fitness_options=mc.FitnessOptions(episodes=2))


def test_curriculum_refines_each_stage(tiny, tmp_path):
    base = dict(heights=(0.0, 0.05), generations=2, population=4, backend="native", num_points=N, seed=1)
    assert mc.CurriculumConfig().refine is None  # off by default
    plain = mc.run_curriculum(tiny, mc.CurriculumConfig(**base, continue_on_failure=True))
    assert all(s.refinement is None for s in plain.stages)
    config = mc.CurriculumConfig(
        **base, continue_on_failure=True, refine=mc.RefineConfig(steps=3, learning_rate=0.05)
    )
    r = mc.run_curriculum(tiny, config)
    # CMA-ES itself is untouched by the option: stage 0 searches exactly as without it.
    np.testing.assert_array_equal(plain.stages[0].best_per_generation, r.stages[0].best_per_generation)
    for s in r.stages:
        info = s.refinement
        assert info["steps"] == 3 and len(info["grad_norms"]) == 3
        assert info["score_after"] >= info["score_before"]
        if info["accepted"]:
            assert s.best_utility == pytest.approx(info["utility_after"], abs=1e-3)
        else:
            assert s.best_utility == pytest.approx(info["utility_before"], abs=1e-3)
    # Each stage starts from the previous stage's (possibly refined) best.
    np.testing.assert_array_equal(r.stages[1].initial_knots, r.stages[0].best_knots)
    path = report.write_metrics(tmp_path, tiny.name, "cpu", r, None)
    jsonschema.validate(json.loads(path.read_text()), report.METRICS_SCHEMA)
    assert "refined" in report.summary_table(r)
    report.plot_curves(tmp_path / "curves.png", r, None)
    again = mc.CurriculumConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
