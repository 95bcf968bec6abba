import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_curriculum import rbf

# Largest N for which a traced (in-jit, float32) interpolation_matrix at eps = T/N stays
# exact at the knots to 1e-5 (measured by test_float32_conditioning_limit; see docs/rbf.md).
FLOAT32_MAX_N = 10


def reference_matrix(n, duration, queries, eps):
    """The definition, in float64: A = Phi_q Phi^-1."""
    t = np.linspace(0, duration, n)
    phi = np.sqrt((np.abs(t[:, None] - t[None, :]) / eps) ** 2 + 1)
    phi_q = np.sqrt((np.abs(queries[:, None] - t[None, :]) / eps) ** 2 + 1)
    return phi_q @ np.linalg.inv(phi)


def test_knot_times_are_linspace():
    np.testing.assert_allclose(rbf.knot_times(5, 4.0), [0, 1, 2, 3, 4])


def test_multiquadric_definition():
    r = jnp.array([0.0, 0.2, 1.0])
    np.testing.assert_allclose(
        rbf.multiquadric(r, 0.2), np.sqrt((np.array([0, 0.2, 1.0]) / 0.2) ** 2 + 1), rtol=1e-6
    )


def test_interpolation_matrix_matches_definition():
    t = jnp.linspace(0, 4.0, 20)
    q = jnp.linspace(0, 4.0, 77)
    a = rbf.interpolation_matrix(t, q, 0.2)
    assert a.shape == (77, 20)
    np.testing.assert_allclose(a, reference_matrix(20, 4.0, np.linspace(0, 4, 77), 0.2), atol=2e-4)


def test_exact_at_knots_float32():
    basis = rbf.make_basis(20, 4.0, 0.002)
    knots = jax.random.uniform(jax.random.PRNGKey(0), (20, 6), minval=-1, maxval=1)
    controls = rbf.decode(basis, knots)
    assert controls.shape == (2000, 6)
    # Knot i sits at t_i = 4 i / 19, which is a control step only at the ends; compare via the matrix.
    a = rbf.interpolation_matrix(basis.knot_times, basis.knot_times, basis.epsilon)
    np.testing.assert_allclose(a @ knots, knots, atol=1e-5)
    np.testing.assert_allclose(controls[0], knots[0], atol=1e-5)
    # A basis whose control steps land on every knot reproduces the knots through decode itself.
    on_grid = rbf.make_basis(5, 4.0, 0.01)  # knots at 0, 1, 2, 3, 4 s = steps 0, 100, ..., 400
    k5 = knots[:5]
    out = rbf.decode(on_grid, k5)
    np.testing.assert_allclose(out[np.array([0, 100, 200, 300])], k5[:4], atol=1e-5)


def _traced_error(n):
    """Max |A u - u| at the knots for A built inside jit (float32 solve)."""
    t = jnp.linspace(0, 4.0, n, dtype=jnp.float32)
    a = jax.jit(lambda t: rbf.interpolation_matrix(t, t, 4.0 / n))(t)
    u = jax.random.uniform(jax.random.PRNGKey(n), (n, 3), minval=-1, maxval=1)
    return float(jnp.max(jnp.abs(a @ u - u)))


@pytest.mark.parametrize("n", [2, 5, FLOAT32_MAX_N])
def test_traced_float32_exact_up_to_documented_n(n):
    assert _traced_error(n) <= 1e-5


def test_float32_conditioning_limit():
    """The documented limit is the real one: N = FLOAT32_MAX_N passes, 2 N does not."""
    assert _traced_error(FLOAT32_MAX_N) <= 1e-5
    assert _traced_error(2 * FLOAT32_MAX_N) > 1e-5


@pytest.mark.parametrize("n", [20, 200, 1000])
def test_concrete_matrix_exact_at_knots_float32(n):
    t = np.linspace(0, 4.0, n)
    a = rbf.interpolation_matrix(t, t, 4.0 / n)
    assert a.dtype == jnp.float32
    u = jax.random.uniform(jax.random.PRNGKey(n), (n, 3), minval=-1, maxval=1)
    assert float(jnp.max(jnp.abs(a @ u - u))) <= 1e-5


def test_make_basis_is_exact_beyond_float32_limit():
    # The basis is built in float64 on the host, so larger N still interpolates exactly.
    basis = rbf.make_basis(100, 4.0, 0.04)
    ref = reference_matrix(100, 4.0, np.arange(100) * 0.04, 0.04)
    np.testing.assert_allclose(basis.matrix, ref, atol=1e-4)


def test_smooth_between_knots():
    basis = rbf.make_basis(10, 1.0, 0.001)
    knots = jnp.sin(jnp.linspace(0, 3, 10))[:, None]
    u = np.asarray(rbf.decode(basis, knots))[:, 0]
    # Bounded first and second differences: no jumps or kinks between knots.
    d1 = np.abs(np.diff(u))
    d2 = np.abs(np.diff(u, 2))
    assert d1.max() < 0.01
    assert d2.max() < 1e-4
    # Between two knots the curve stays near them (no wild overshoot for smooth data).
    assert u.min() > -0.2 and u.max() < 1.2


def test_batch_vmap_equals_loop():
    basis = rbf.make_basis(20, 4.0, 0.01)
    knots = jax.random.normal(jax.random.PRNGKey(1), (5, 20, 6))
    batched = rbf.decode(basis, knots)
    vmapped = jax.vmap(lambda k: rbf.decode(basis, k))(knots)
    looped = jnp.stack([rbf.decode(basis, k) for k in knots])
    np.testing.assert_allclose(batched, looped, atol=1e-5)
    np.testing.assert_allclose(vmapped, looped, atol=1e-5)


def test_decode_asks_for_full_float32_products():
    # On a GPU the default matmul precision is TF32 (10 mantissa bits): about 1e-3 rad of control
    # error, which a chaotic jump amplifies. The CPU cannot show the difference, so check the request.
    basis = rbf.make_basis(20, 4.0, 0.01)
    jaxpr = str(jax.make_jaxpr(lambda k: rbf.decode(basis, k))(jnp.zeros((3, 20, 6))))
    assert "precision=(Precision.HIGHEST, Precision.HIGHEST)" in jaxpr


def test_jit_and_grad_finite():
    basis = rbf.make_basis(20, 4.0, 0.01)
    knots = jax.random.normal(jax.random.PRNGKey(2), (20, 6))
    f = jax.jit(lambda k: jnp.sum(jnp.square(rbf.decode(basis, k))))
    g = jax.grad(f)(knots)
    assert g.shape == knots.shape
    assert bool(jnp.all(jnp.isfinite(g)))
    assert float(jnp.linalg.norm(g)) > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_points": 1, "duration": 4.0, "control_dt": 0.01}, "num_points"),
        ({"num_points": 20, "duration": 0.0, "control_dt": 0.01}, "duration"),
        ({"num_points": 20, "duration": -1.0, "control_dt": 0.01}, "duration"),
        ({"num_points": 20, "duration": 4.0, "control_dt": 0.0}, "control_dt"),
        ({"num_points": 20, "duration": 4.0, "control_dt": 5.0}, "control_dt"),
        ({"num_points": 20, "duration": 4.0, "control_dt": 0.01, "epsilon": 0.0}, "epsilon"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rbf.make_basis(**kwargs)


def test_bad_knot_shape():
    basis = rbf.make_basis(20, 4.0, 0.01)
    with pytest.raises(ValueError, match="knots must have shape"):
        rbf.decode(basis, jnp.zeros((19, 6)))
    with pytest.raises(ValueError, match="floating"):
        rbf.decode(basis, jnp.zeros((20, 6), jnp.int32))
    with pytest.raises(ValueError, match="at least 2"):
        rbf.interpolation_matrix(jnp.zeros(1), jnp.zeros(3), 1.0)
    with pytest.raises(ValueError, match="epsilon"):
        rbf.interpolation_matrix(jnp.linspace(0, 1, 3), jnp.zeros(3), -1.0)
