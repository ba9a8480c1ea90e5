"""Planner (eqs. 4-5): closed-form optimum on a hand-built linear model, exact first step, finite
differences through the real model, the actor's proposal, the action box, jit and vmap."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax.cmc import model as cmc_model
from cmc_jax.cmc import planner
from cmc_jax.config import CMCConfig

H = 3

# A hand-built linear world: phi' = A phi + B a and r = w.phi + u.a + b.
LINEAR = {
    "A": np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.1, 0.0, 0.7]]),
    "B": np.array([[0.5, 0.0], [0.0, 0.5], [0.2, -0.3]]),
    "w": np.array([0.3, -0.2, 0.1]),
    "u": np.array([0.4, 0.1]),
    "b": np.array(-0.1),
}
PHI_T = np.array([0.2, -0.1, 0.3])


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """A fake world model with the `apply` of LatentModel (Acme's mppi_test does the same)."""

    def apply(self, params, phi, a):
        return params["A"] @ phi + params["B"] @ a, params["w"] @ phi + params["u"] @ a + params[
            "b"
        ]


def encoding_actor(phi):
    """Writes phi into the action, so each proposed action tells which latent it was given."""
    return 0.5 * jnp.tanh(phi[:2])


def _linear_params():
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), LINEAR)


def _numpy_proposal():
    phi, actions = PHI_T, []
    for _ in range(H):
        actions.append(0.5 * np.tanh(phi[:2]))
        phi = LINEAR["A"] @ phi + LINEAR["B"] @ actions[-1]
    return np.stack(actions)


def _numpy_return_and_gradient(actions):
    """sum_h r_hat_h is affine in the action sequence: s(a) = s0 + g . a, g worked out by hand.

    r_h = w.phi_h + u.a_h + b with phi_h = A^h phi + sum_{j<h} A^(h-1-j) B a_j, so
    d s / d a_j = u + B^T sum_{h=j+1}^{H-1} (A^T)^(h-1-j) w.
    """
    A, B, w, u, b = (LINEAR[k] for k in "ABwub")
    phi, total = PHI_T, 0.0
    for a_h in actions:
        total += w @ phi + u @ a_h + b
        phi = A @ phi + B @ a_h
    g = np.stack(
        [
            u + B.T @ sum(np.linalg.matrix_power(A.T, h - 1 - j) @ w for h in range(j + 1, H))
            if j < H - 1
            else u
            for j in range(H)
        ]
    )
    return total, g


@pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])
def test_one_step_is_the_analytic_gradient_step(jit):
    r_star, lr = 1.0, 0.1
    a0 = _numpy_proposal()
    s0, g = _numpy_return_and_gradient(a0)
    # dL/da = -2 (R* - s) ds/da (eq. 4), then a <- a - alpha_plan dL/da (eq. 5).
    expected = a0 - lr * (-2.0 * (r_star - s0) * g)
    assert np.all(np.abs(expected) < 1.0)  # the box must not be active for this check

    def run(params, phi):
        return planner.plan(
            LinearModel(), params, encoding_actor, phi, horizon=H, iters=1, lr=lr, r_star=r_star
        )

    action, info = (jax.jit(run) if jit else run)(_linear_params(), jnp.asarray(PHI_T, jnp.float32))
    np.testing.assert_allclose(info.actions, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(action, expected[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(info.loss_init, (r_star - s0) ** 2, rtol=1e-5)
    s1, _ = _numpy_return_and_gradient(expected)
    np.testing.assert_allclose(info.loss_final, (r_star - s1) ** 2, rtol=1e-4)
    assert info.loss_final < info.loss_init


def test_converges_to_the_closed_form_optimum():
    # Every gradient of (R* - s0 - g.a)^2 is parallel to g, so descent from a0 ends at the point of
    # the solution set {s(a) = R*} nearest to a0: a* = a0 + g (R* - s0) / ||g||^2.
    r_star, lr, iters = 0.5, 0.1, 300
    a0 = _numpy_proposal()
    s0, g = _numpy_return_and_gradient(a0)
    optimum = a0 + g * (r_star - s0) / np.sum(g**2)
    assert np.all(np.abs(optimum) < 1.0)
    action, info = jax.jit(
        lambda p, phi: planner.plan(
            LinearModel(), p, encoding_actor, phi, horizon=H, iters=iters, lr=lr, r_star=r_star
        )
    )(_linear_params(), jnp.asarray(PHI_T, jnp.float32))
    np.testing.assert_allclose(info.actions, optimum, atol=1e-5)
    np.testing.assert_allclose(action, optimum[0], atol=1e-5)
    assert info.loss_final < 1e-9 < info.loss_init


def test_proposal_uses_the_actor_at_each_predicted_latent():
    params = _linear_params()
    phi = jnp.asarray(PHI_T, jnp.float32)
    proposal = planner.propose(LinearModel(), params, encoding_actor, phi, H)
    expected = _numpy_proposal()
    # The latents drift over the horizon, so reusing phi for every step would fail here.
    assert not np.allclose(expected[1:], expected[0], atol=1e-3)
    np.testing.assert_allclose(proposal, expected, rtol=1e-6, atol=1e-7)


@pytest.fixture(scope="module")
def latent_model():
    return cmc_model.make_model(CMCConfig(model_hidden=8), 4, 2)


def _tanh_actor(phi):
    return jnp.tanh(phi[:2] - phi[2:])


def test_zero_iterations_return_the_actors_proposal_exactly(latent_model):
    params = latent_model.init(jax.random.PRNGKey(0))
    phi = jax.random.normal(jax.random.PRNGKey(1), (4,))
    action, info = jax.jit(
        lambda p, phi: planner.plan(
            latent_model, p, _tanh_actor, phi, horizon=H, iters=0, lr=0.1, r_star=1.0
        )
    )(params, phi)
    np.testing.assert_array_equal(action, _tanh_actor(phi))
    np.testing.assert_array_equal(
        info.actions, planner.propose(latent_model, params, _tanh_actor, phi, H)
    )
    np.testing.assert_array_equal(info.loss_final, info.loss_init)


def test_gradient_matches_central_finite_differences(latent_model):
    r_star, lr, eps = 1.0, 0.01, 1e-6
    with jax.enable_x64(True):
        params = jax.tree.map(
            lambda x: x.astype(jnp.float64), latent_model.init(jax.random.PRNGKey(3))
        )
        # A larger output layer makes the reward depend strongly on the actions and latents.
        params["params"]["R_hat"]["kernel"] = 3.0 * params["params"]["R_hat"]["kernel"]
        phi = jax.random.normal(jax.random.PRNGKey(4), (4,), jnp.float64)
        a0 = np.asarray(planner.propose(latent_model, params, _tanh_actor, phi, H))

        loss_fn = jax.jit(functools.partial(planner.plan_loss, latent_model, params, phi))

        def loss(actions):
            return float(loss_fn(actions, r_star))

        fd = np.zeros_like(a0)
        for idx in np.ndindex(a0.shape):
            step = np.zeros_like(a0)
            step[idx] = eps
            fd[idx] = (loss(a0 + step) - loss(a0 - step)) / (2 * eps)
        grad = jax.jit(jax.grad(loss_fn))(a0, r_star)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
        assert np.abs(fd).max() > 1e-2  # the check must not pass on a vanishing gradient

        expected = a0 - lr * fd
        assert np.all(np.abs(expected) < 1.0)
        _, info = jax.jit(
            lambda p, phi: planner.plan(
                latent_model, p, _tanh_actor, phi, horizon=H, iters=1, lr=lr, r_star=r_star
            )
        )(params, phi)
        np.testing.assert_allclose(info.actions, expected, rtol=1e-7, atol=1e-9)


def test_actions_stay_in_the_box(latent_model):
    params = latent_model.init(jax.random.PRNGKey(5))

    def out_of_range_actor(phi):
        return jnp.array([3.0, -0.2]) + 0.0 * phi[:2]

    # An unreachable R* with a big step rate drives the plan hard against the box.
    action, info = planner.plan(
        latent_model,
        params,
        out_of_range_actor,
        jnp.ones(4),
        horizon=H,
        iters=20,
        lr=10.0,
        r_star=100.0,
    )
    assert np.all(np.abs(info.actions) <= 1.0)
    assert np.any(np.abs(info.actions) == 1.0)
    np.testing.assert_array_equal(action, info.actions[0])
    proposal = planner.propose(latent_model, params, out_of_range_actor, jnp.ones(4), H)
    np.testing.assert_array_equal(proposal, jnp.broadcast_to(jnp.array([1.0, -0.2]), (H, 2)))


def test_make_planner_jits_and_vmaps_over_seeds(latent_model):
    cfg = CMCConfig(model_hidden=8, horizon=H, plan_iters=10, plan_lr=0.1, r_star=1.0)
    plan_fn = planner.make_planner(cfg, latent_model)
    seeds = 4
    keys = jax.random.split(jax.random.PRNGKey(6), seeds)
    params = jax.vmap(latent_model.init)(keys)
    shifts = jnp.linspace(-0.5, 0.5, seeds)[:, None]
    phi = jax.random.normal(jax.random.PRNGKey(7), (seeds, 4))

    def one_seed(p, shift, phi):
        return plan_fn(p, lambda x: jnp.tanh(x[:2] + shift), phi)

    actions, infos = jax.jit(jax.vmap(one_seed))(params, shifts, phi)
    assert actions.shape == (seeds, 2) and infos.actions.shape == (seeds, H, 2)

    @jax.jit
    def reference(p, shift, phi):
        return planner.plan(
            latent_model,
            p,
            lambda x: jnp.tanh(x[:2] + shift),
            phi,
            horizon=cfg.horizon,
            iters=cfg.plan_iters,
            lr=cfg.plan_lr,
            r_star=cfg.r_star,
        )

    for i in range(seeds):
        ref_action, ref_info = reference(
            jax.tree.map(lambda x, i=i: x[i], params), shifts[i], phi[i]
        )
        np.testing.assert_allclose(actions[i], ref_action, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(infos.loss_final[i], ref_info.loss_final, rtol=1e-5, atol=1e-7)
    assert np.all(infos.loss_final < infos.loss_init)


@dataclasses.dataclass(frozen=True)
class InBoxUnits:
    """The same function of the box action a as `inner` is of u = s a: M'(phi, a) = M(phi, s a)."""

    inner: cmc_model.LatentModel
    scale: float

    def apply(self, params, phi, a):
        return self.inner.apply(params, phi, self.scale * a)


@pytest.mark.parametrize("loss", ["return", "per_step"])
def test_a_plan_in_env_units_with_alpha_is_a_box_plan_with_alpha_over_s_squared(latent_model, loss):
    # The paper plans in the units sent to the env (s = 20): for the same function of the action,
    # a step alpha there moves the box action by alpha / s^2 times the box gradient.
    model, params = latent_model, latent_model.init(jax.random.PRNGKey(3))
    s, alpha = 20.0, 4.0
    phi = jnp.linspace(-0.5, 0.5, 4)
    kw = dict(horizon=H, iters=5, r_star=1.0, loss=loss)
    a_env, info_env = planner.plan(model, params, _tanh_actor, phi, lr=alpha, action_scale=s, **kw)
    a_box, info_box = planner.plan(
        InBoxUnits(model, s), params, _tanh_actor, phi, lr=alpha / s**2, **kw
    )
    np.testing.assert_allclose(a_env, a_box, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(info_env.actions, info_box.actions, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(info_env.loss_final, info_box.loss_final, rtol=1e-5)
    # ... and the steps moved the plan, so this is not the equality of two untouched proposals.
    assert not np.allclose(info_env.loss_final, info_env.loss_init, rtol=1e-3)


def test_per_step_loss_is_half_the_sum_of_squares_by_hand():
    params = _linear_params()
    actions = jnp.asarray(_numpy_proposal(), jnp.float32)
    A, B, w, u, b = (LINEAR[k] for k in "ABwub")
    phi, r = PHI_T, []
    for a_h in np.asarray(actions, np.float64):
        r.append(w @ phi + u @ a_h + b)
        phi = A @ phi + B @ a_h
    expected = 0.5 * np.sum(np.square(0.7 - np.array(r)))
    got = planner.plan_loss(LinearModel(), params, jnp.asarray(PHI_T), actions, 0.7, "per_step")
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    with pytest.raises(ValueError, match="unknown plan loss"):
        planner.plan_loss(LinearModel(), params, jnp.asarray(PHI_T), actions, 0.7, "huber")


def test_unclipped_steps_may_leave_the_box_and_clipped_ones_stay_in_it():
    # A linear reward with a steep slope pushes the plan far out in a few steps.
    params = _linear_params()
    params = {**params, "u": jnp.array([40.0, -40.0])}
    kw = dict(horizon=H, iters=5, lr=1.0, r_star=1e3)
    free, _ = planner.plan(
        LinearModel(), params, encoding_actor, jnp.asarray(PHI_T), clip=False, **kw
    )
    boxed, _ = planner.plan(LinearModel(), params, encoding_actor, jnp.asarray(PHI_T), **kw)
    assert float(jnp.max(jnp.abs(free))) > 1.0
    assert float(jnp.max(jnp.abs(boxed))) <= 1.0


def test_auto_unroll_writes_the_loops_out_on_a_gpu_only():
    # the config's default: unrolled where acting is launch-bound (a GPU), loops elsewhere
    assert planner.resolve_unroll("auto", "gpu") is True
    assert planner.resolve_unroll("auto", "cpu") is False
    assert planner.resolve_unroll("auto") is (jax.default_backend() == "gpu")
    assert [planner.resolve_unroll(u, "gpu") for u in (False, True)] == [False, True]
    with pytest.raises(ValueError, match="unroll must be"):
        planner.resolve_unroll("yes")
    assert CMCConfig().plan_unroll == "auto"


@pytest.mark.parametrize("loss", ["return", "per_step"])
def test_unrolled_loops_give_the_same_plan(latent_model, loss):
    # unroll=True writes the H-step unrolls and the K steps out instead of lax.scan loops: the
    # same arithmetic, so the same plan to float rounding, and no loop left in the program.
    params = latent_model.init(jax.random.PRNGKey(8))
    phi = jax.random.normal(jax.random.PRNGKey(9), (4,))

    def run(unroll):
        return planner.plan(
            latent_model,
            params,
            _tanh_actor,
            phi,
            horizon=H,
            iters=7,
            lr=0.3,
            r_star=2.0,
            action_scale=20.0,
            loss=loss,
            unroll=unroll,
        )

    plan = jax.jit(run, static_argnums=0)
    (a_loop, loop), (a_flat, flat) = plan(False), plan(True)
    np.testing.assert_allclose(a_flat, a_loop, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(flat.actions, loop.actions, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(flat.loss_final, loop.loss_final, rtol=1e-5)
    proposal = planner.propose(latent_model, params, _tanh_actor, phi, H, 20.0) / 20.0
    assert float(jnp.abs(loop.actions - proposal).max()) > 1e-3  # the plan moved
    lowered = {u: jax.jit(run, static_argnums=0).lower(u).as_text() for u in (False, True)}
    assert "stablehlo.while" in lowered[False] and "stablehlo.while" not in lowered[True]
