"""The CMC components: latent model (P_hat, R_hat), gradient planner, learning progress and switch.

`model` trains the latent dynamics model on L_model (eq. 3); `planner.plan` optimises an action
sequence on L_plan (eqs. 4-5); `curiosity` keeps LP (eqs. 9-10), the intrinsic reward (eq. 11) and
the switch of Algorithm 1 line 12.
"""

from cmc_jax.cmc import curiosity, model, planner
from cmc_jax.cmc.curiosity import CuriosityState, decay_time, select_action, total_reward
from cmc_jax.cmc.model import (
    LatentModel,
    ModelState,
    init_state,
    make_model,
    make_model_update,
    model_loss,
    prediction_error,
)
from cmc_jax.cmc.planner import PlanInfo, make_planner, plan, plan_loss, propose

__all__ = [
    "CuriosityState",
    "LatentModel",
    "ModelState",
    "PlanInfo",
    "curiosity",
    "decay_time",
    "init_state",
    "make_model",
    "make_model_update",
    "make_planner",
    "model",
    "model_loss",
    "plan",
    "plan_loss",
    "planner",
    "prediction_error",
    "propose",
    "select_action",
    "total_reward",
]
