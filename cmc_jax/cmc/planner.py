"""Gradient-based model-predictive planner in the learned latent space (paper Sec. IV-A, Fig. 2).

From the current encoding phi the planner
  1. builds the action proposal a^(0)_{t:t+H-1} by unrolling the latent model H steps with the
     actor choosing a^(0)_h = mu(phi_hat_h) at each predicted latent (phi_hat_t = phi);
  2. takes K gradient steps a^(i+1) = a^(i) - alpha_plan * grad L_plan(a^(i)) (eq. 5) on
     L_plan = (R* - sum_h r_hat_h)^2 (eq. 4), the r_hat_h coming from re-unrolling the model from
     phi with the current sequence (backprop through time);
  3. returns the first action of the optimised plan.

The paper names the executed action a^(K-1) after "K iterations"; we read that as K gradient steps
starting from the proposal, so K = 0 executes the actor's proposal unchanged.

Units. The actor's tanh output a lies in the box [-1, 1]; the planner and the latent model work in
u = s a, `action_scale` s. The paper plans in the units sent to the environment, s = the maximum
step of 20 ("The actor's scaled output is multiplied by a maximum step of 20 units before being
sent to the model-based planner or the environment"); s = 1 plans in the box itself (the authors'
code). For a model M of u, the same function of a is M(s a), its gradient in a is s times that in
u, and a step alpha in u moves a by alpha / s^2 times the step in a: a plan in units s with alpha
equals a plan in the box with alpha / s^2 (tested). The returned action is in the box, a = u / s.

Plain gradient steps can leave the box, where the model was never trained and the env would
saturate anyway, so by default every iterate is clipped back to it (projected gradient descent;
`clip=False` is the authors' unclipped step). The proposal is clipped too; for a tanh actor that
changes nothing.

The loss is eq. 4's (R* - sum_h r_hat_h)^2 ('return') or the authors' 1/2 sum_h (R* - r_hat_h)^2
('per_step', R* = 1 in their code).

`plan` is for one example (phi [latent_dim]); vmap it over seeds or batches outside.

`unroll=True` writes the H-step unrolls and the K gradient steps out as straight-line code
instead of `lax.scan` loops: the same arithmetic in fewer, larger kernels (XLA:CPU's HLO of an
authors reach pixel episode: 2167 -> 1476 kernels a step), for a GPU whose acting step is bound by
kernel launches; compile time grows with H x K. `unroll='auto'` (the config's default) writes
them out on a GPU only (resolve_unroll; on an H100 the 20 runs' action choice 0.70 -> 0.27 ms).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
from flax import struct

from cmc_jax.cmc.model import LatentModel, Params
from cmc_jax.config import CMCConfig

Actor = Callable[[jax.Array], jax.Array]

ACTION_LOW = -1.0
ACTION_HIGH = 1.0


@struct.dataclass
class PlanInfo:
    """Diagnostics of one call of `plan`."""

    loss_init: jax.Array
    """L_plan (eq. 4) of the proposal a^(0)."""
    loss_final: jax.Array
    """L_plan of the returned plan a^(K)."""
    actions: jax.Array
    """[H, action_size]: the optimised plan a^(K)_{t:t+H-1} in the box (u / s); its first row is
    the action taken."""


def _clip(actions: jax.Array, bound: float | jax.Array = ACTION_HIGH) -> jax.Array:
    return jnp.clip(actions, -bound, bound)


def propose(
    model: LatentModel,
    params: Params,
    actor: Actor,
    phi: jax.Array,
    horizon: int,
    action_scale: float = 1.0,
    unroll: bool | str = False,
) -> jax.Array:
    """The actor's proposal u^(0)_{t:t+H-1} [H, action_size] in the model's units, u^(0)_h =
    s mu(phi_hat_h) (Fig. 2)."""
    return _propose(model, params, actor, phi, horizon, action_scale, unroll)[1]


def _propose(model, params, actor, phi, horizon, action_scale, unroll=False):
    """(a^(0) in the box, u^(0) = s a^(0)), both [H, action_size]."""
    chex.assert_rank(phi, 1)

    def step(phi_h, _):
        a_h = _clip(actor(phi_h))
        u_h = action_scale * a_h
        phi_next, _ = model.apply(params, phi_h, u_h)
        return phi_next, (a_h, u_h)

    _, (a, u) = jax.lax.scan(step, phi, None, length=horizon, unroll=_unroll(unroll))
    return a, u


def resolve_unroll(unroll: bool | str, backend: str | None = None) -> bool:
    """`unroll` with 'auto' resolved for `backend` (default: JAX's): written out on a GPU, whose
    acting step is bound by kernel launches (BENCHMARKS.md: the H100's action choice 2.6x
    faster), loops elsewhere (XLA:CPU gains less and compiles longer)."""
    if unroll == "auto":
        return (backend or jax.default_backend()) == "gpu"
    if type(unroll) is not bool:
        raise ValueError(f"unroll must be True, False or 'auto', got {unroll!r}")
    return unroll


def _unroll(unroll: bool | str) -> int | bool:
    """lax.scan's unroll argument: every step written out, or none."""
    return True if resolve_unroll(unroll) else 1


def plan_loss(
    model: LatentModel,
    params: Params,
    phi: jax.Array,
    actions: jax.Array,
    r_star: float | jax.Array,
    kind: str = "return",
    unroll: bool | str = False,
) -> jax.Array:
    """L_plan = (R* - sum_{h=t}^{t+H-1} r_hat_h)^2 (eq. 4, 'return') or 1/2 sum_h (R* - r_hat_h)^2
    ('per_step', the authors'), with r_hat_h = R_hat(phi_hat_h, a_h) along the model's own unroll
    phi_hat_{h+1} = P_hat(phi_hat_h, a_h) from phi_hat_t = phi (actions in the model's units)."""
    chex.assert_rank([phi, actions], [1, 2])

    def step(phi_h, a_h):
        phi_next, r_h = model.apply(params, phi_h, a_h)
        return phi_next, r_h

    _, r_hat = jax.lax.scan(step, phi, actions, unroll=_unroll(unroll))
    if kind == "return":
        return jnp.square(r_star - jnp.sum(r_hat))
    if kind == "per_step":
        return 0.5 * jnp.sum(jnp.square(r_star - r_hat))
    raise ValueError(f"unknown plan loss {kind!r}; choose 'return' or 'per_step'")


def plan(
    model: LatentModel,
    model_params: Params,
    actor: Actor,
    phi: jax.Array,
    *,
    horizon: int,
    iters: int,
    lr: float | jax.Array,
    r_star: float | jax.Array,
    action_scale: float = 1.0,
    loss: str = "return",
    clip: bool = True,
    unroll: bool | str = False,
) -> tuple[jax.Array, PlanInfo]:
    """Plan from phi and return (a_t [action_size], PlanInfo): the first action of the plan
    after K = `iters` steps of eq. 5 with alpha_plan = `lr` on L_plan (`loss`: eq. 4 or the
    authors') over H = `horizon`, in units u = `action_scale` a (module docstring); a_t = u_t / s.

    `model` needs only `apply(params, phi, u) -> (phi_next_hat, r_hat)`; `actor` maps one latent
    [latent_dim] to one action [action_size] in the box. Jittable with model, actor, horizon,
    iters, action_scale, loss, clip and unroll static; lr and r_star may be traced (a per-run
    value). `unroll`: the loops written out (module docstring), the same plan; 'auto': on a GPU
    only (resolve_unroll).
    """
    chex.assert_rank(phi, 1)
    if horizon < 1 or iters < 0:
        raise ValueError(f"need horizon >= 1 and iters >= 0, got H={horizon}, K={iters}")
    if action_scale <= 0:
        raise ValueError(f"action_scale must be > 0, got {action_scale}")
    loss_fn = functools.partial(
        plan_loss, model, model_params, phi, r_star=r_star, kind=loss, unroll=unroll
    )

    def descend(actions, _):
        stepped = actions - lr * jax.grad(loss_fn)(actions)
        return (_clip(stepped, action_scale) if clip else stepped), None

    box_proposal, proposal = _propose(
        model, model_params, actor, phi, horizon, action_scale, unroll
    )
    actions, _ = jax.lax.scan(descend, proposal, None, length=iters, unroll=_unroll(unroll))
    # Back in the box as the proposal plus the plan's change, so that K = 0 returns the actor's
    # action exactly (u / s would differ from it by a rounding).
    in_box = box_proposal + (actions - proposal) / action_scale
    info = PlanInfo(loss_init=loss_fn(proposal), loss_final=loss_fn(actions), actions=in_box)
    return in_box[0], info


def make_planner(cfg: CMCConfig, model: LatentModel, action_scale: float = 1.0):
    """`plan` with H, K, alpha_plan, R*, the loss and clipping bound from cfg and the units' scale
    s (config.plan_action_scale): `planner(model_params, actor, phi)`."""
    return functools.partial(
        plan,
        model,
        horizon=cfg.horizon,
        iters=cfg.plan_iters,
        lr=cfg.plan_lr,
        r_star=cfg.r_star,
        action_scale=action_scale,
        loss=cfg.plan_loss,
        clip=cfg.plan_clip,
        unroll=cfg.plan_unroll,
    )
