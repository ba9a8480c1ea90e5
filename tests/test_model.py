"""Latent dynamics model: forward pass, e^prd and L_model (eq. 3) against numpy, Adam update."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax.cmc import model as cmc_model
from cmc_jax.config import CMCConfig

LATENT, ACTIONS, HIDDEN = 5, 3, 16


@pytest.fixture(scope="module")
def latent_model():
    return cmc_model.make_model(CMCConfig(model_hidden=HIDDEN), LATENT, ACTIONS)


def _batch(seed, n):
    rng = np.random.default_rng(seed)
    return (
        rng.normal(size=(n, LATENT)).astype(np.float32),
        rng.uniform(-1, 1, size=(n, ACTIONS)).astype(np.float32),
        rng.normal(size=(n, LATENT)).astype(np.float32),
        rng.normal(size=(n,)).astype(np.float32),
    )


def _numpy_forward(params, phi, a):
    p = jax.tree.map(np.asarray, params)["params"]
    h = np.tanh(np.concatenate([phi, a], -1) @ p["hidden"]["kernel"] + p["hidden"]["bias"])
    phi_next = h @ p["P_hat"]["kernel"] + p["P_hat"]["bias"]
    r = h @ p["R_hat"]["kernel"][:, 0] + p["R_hat"]["bias"][0]
    return phi_next, r


def test_make_model_uses_config_and_paper_layout(latent_model):
    params = latent_model.init(jax.random.PRNGKey(0))["params"]
    assert latent_model == cmc_model.LatentModel(LATENT, ACTIONS, HIDDEN)
    assert params["hidden"]["kernel"].shape == (LATENT + ACTIONS, HIDDEN)
    assert params["P_hat"]["kernel"].shape == (HIDDEN, LATENT)
    assert params["R_hat"]["kernel"].shape == (HIDDEN, 1)


def test_apply_single_and_batched_match_numpy(latent_model):
    params = latent_model.init(jax.random.PRNGKey(1))
    phi, a, _, _ = _batch(0, 7)
    phi_next, r = latent_model.apply(params, phi, a)
    assert phi_next.shape == (7, LATENT) and r.shape == (7,)
    ref_phi, ref_r = _numpy_forward(params, phi, a)
    np.testing.assert_allclose(phi_next, ref_phi, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(r, ref_r, rtol=1e-5, atol=1e-6)
    one_phi, one_r = latent_model.apply(params, phi[2], a[2])
    assert one_phi.shape == (LATENT,) and one_r.shape == ()
    np.testing.assert_allclose(one_phi, ref_phi[2], rtol=1e-5, atol=1e-6)


def test_apply_rejects_wrong_action_size(latent_model):
    params = latent_model.init(jax.random.PRNGKey(1))
    with pytest.raises(AssertionError):
        latent_model.apply(params, jnp.zeros(LATENT), jnp.zeros(ACTIONS + 1))


def test_prediction_error_and_loss_by_hand(latent_model):
    # Zero kernels leave only the biases: P_hat = b_P and R_hat = b_R whatever the input.
    params = jax.tree.map(jnp.zeros_like, latent_model.init(jax.random.PRNGKey(0)))
    params["params"]["P_hat"]["bias"] = jnp.array([1.0, 0.0, 0.0, 0.0, 2.0])
    params["params"]["R_hat"]["bias"] = jnp.array([0.5])
    phi = jnp.zeros((2, LATENT))
    a = jnp.zeros((2, ACTIONS))
    phi_next = jnp.array([[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0, 2.0]])
    r_ext = jnp.array([0.0, -0.5])
    # Sample 0: 1 + 4 + 0.25; sample 1: 0 + 1 + 0 + 0 + 0 + (0.5 + 0.5)^2.
    e = cmc_model.prediction_error(latent_model, params, phi, a, phi_next, r_ext)
    np.testing.assert_allclose(e, [5.25, 2.0])
    loss = cmc_model.model_loss(latent_model, params, phi, a, phi_next, r_ext)
    np.testing.assert_allclose(loss, 3.625)


def test_loss_matches_numpy(latent_model):
    params = latent_model.init(jax.random.PRNGKey(2))
    phi, a, phi_next, r_ext = _batch(1, 11)
    ref_phi, ref_r = _numpy_forward(params, phi, a)
    ref_e = np.sum((ref_phi - phi_next) ** 2, -1) + (ref_r - r_ext) ** 2
    e = cmc_model.prediction_error(latent_model, params, phi, a, phi_next, r_ext)
    np.testing.assert_allclose(e, ref_e, rtol=1e-5)
    loss = jax.jit(cmc_model.model_loss, static_argnums=0)(
        latent_model, params, phi, a, phi_next, r_ext
    )
    np.testing.assert_allclose(loss, ref_e.mean(), rtol=1e-5)


def _teacher_batch(latent_model, n):
    # Targets from another network of the same shape, so a perfect fit exists.
    teacher = latent_model.init(jax.random.PRNGKey(42))
    phi, a, _, _ = _batch(3, n)
    phi_next, r = latent_model.apply(teacher, phi, a)
    return phi, a, phi_next, r


def test_update_lowers_loss_on_a_fixed_batch(latent_model):
    cfg = CMCConfig(model_hidden=HIDDEN)
    update = cmc_model.make_model_update(latent_model, cfg)
    batch = _teacher_batch(latent_model, 32)
    state = cmc_model.init_state(latent_model, cfg, jax.random.PRNGKey(0))

    @jax.jit
    def train(state):
        return jax.lax.scan(lambda s, _: update(s, *batch), state, None, length=400)

    first_loss = cmc_model.model_loss(latent_model, state.params, *batch)
    state, losses = train(state)
    final_loss = cmc_model.model_loss(latent_model, state.params, *batch)
    # The reported loss is L_model before each step.
    np.testing.assert_allclose(losses[0], first_loss, rtol=1e-6)
    assert final_loss < 0.1 * first_loss
    assert np.all(np.isfinite(losses))


def test_update_vmaps_over_seeds(latent_model):
    cfg = CMCConfig(model_hidden=HIDDEN)
    update = cmc_model.make_model_update(latent_model, cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    states = jax.vmap(lambda k: cmc_model.init_state(latent_model, cfg, k))(keys)
    batches = jax.tree.map(lambda x: jnp.stack([x, 2 * x, -x]), _teacher_batch(latent_model, 8))
    new_states, losses = jax.jit(jax.vmap(update))(states, *batches)
    assert losses.shape == (3,)
    one_update = jax.jit(update)
    for i in range(3):
        state_i = cmc_model.init_state(latent_model, cfg, keys[i])
        ref_state, ref_loss = one_update(state_i, *jax.tree.map(lambda x, i=i: x[i], batches))
        np.testing.assert_allclose(losses[i], ref_loss, rtol=1e-6)
        jax.tree.map(
            lambda x, y, i=i: np.testing.assert_allclose(x[i], y, rtol=1e-5, atol=1e-7),
            new_states.params,
            ref_state.params,
        )


def test_norm_prediction_error_and_bounded_heads_by_hand():
    """The authors' e = ||P_hat - phi'|| + |R_hat - r| and their sigmoid / tanh heads."""
    cfg = CMCConfig(model_hidden=5, model_heads="bounded")
    m = cmc_model.make_model(cfg, 3, 2)
    params = m.init(jax.random.PRNGKey(0))
    phi = jax.random.normal(jax.random.PRNGKey(1), (6, 3)) * 3
    a = jax.random.normal(jax.random.PRNGKey(2), (6, 2)) * 3
    phi_next = jax.random.normal(jax.random.PRNGKey(3), (6, 3))
    r = jnp.linspace(-2, 2, 6)
    p_hat, r_hat = m.apply(params, phi, a)
    assert float(p_hat.min()) >= 0.0 and float(p_hat.max()) <= 1.0
    assert float(jnp.abs(r_hat).max()) <= 1.0
    # The bounded heads are the linear ones squashed.
    lin = cmc_model.make_model(CMCConfig(model_hidden=5), 3, 2)
    p_lin, r_lin = lin.apply(params, phi, a)
    np.testing.assert_allclose(p_hat, jax.nn.sigmoid(p_lin), rtol=1e-6)
    np.testing.assert_allclose(r_hat, jnp.tanh(r_lin), rtol=1e-6)
    got = cmc_model.prediction_error(m, params, phi, a, phi_next, r, "norm")
    pn, rn = np.asarray(p_hat, np.float64), np.asarray(r_hat, np.float64)
    expected = np.linalg.norm(pn - np.asarray(phi_next), axis=-1) + np.abs(rn - np.asarray(r))
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    sq = cmc_model.prediction_error(m, params, phi, a, phi_next, r)
    expected_sq = np.sum((pn - np.asarray(phi_next)) ** 2, -1) + (rn - np.asarray(r)) ** 2
    np.testing.assert_allclose(sq, expected_sq, rtol=1e-5)
