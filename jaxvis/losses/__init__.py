"""Pure RL maths shared by the agents: returns, policy, value and temperature losses."""

from jaxvis.losses.policy import (
    clipped_surrogate,
    clipped_surrogate_loss,
    dpg_loss,
    ipg_actor_loss,
    normalize_advantages,
    sac_actor_loss,
    taylor_advantage,
)
from jaxvis.losses.returns import episode_discounts, gae, lambda_returns
from jaxvis.losses.temperature import default_target_entropy, temperature_loss
from jaxvis.losses.value import (
    broadcast_mse_loss,
    broadcast_td_loss,
    mse_loss,
    soft_q_target,
    td_target,
)

__all__ = [
    "broadcast_mse_loss",
    "broadcast_td_loss",
    "clipped_surrogate",
    "clipped_surrogate_loss",
    "default_target_entropy",
    "dpg_loss",
    "episode_discounts",
    "gae",
    "ipg_actor_loss",
    "lambda_returns",
    "mse_loss",
    "normalize_advantages",
    "sac_actor_loss",
    "soft_q_target",
    "taylor_advantage",
    "td_target",
    "temperature_loss",
]
