"""PPO (Schulman et al. 2017) with circuit or classical actors and critics (docs/model.md
section 10), whole-loop jitted in PureJaxRL's style:

    import jax
    from qrl.agents.ppo import PPOConfig, make_train
    from qrl.models.qnetwork import ModelConfig

    train = make_train(PPOConfig(), "CartPole-v1",
                       ModelConfig(variant="pqc", arch="pqc", layers=5))
    out = jax.jit(jax.vmap(train))(jax.random.split(jax.random.PRNGKey(0), 8))  # 8 seeds
    out["metrics"]["episode_return"]  # [8, num_updates]

Modules: config (PPOConfig), rules (gae, clipped losses, entropy, KL: unbatched), rollout
(the rollout buffer, advantages, minibatches), policy (actor and critic from qrl's models),
update (the pure update), train (make_train).
"""

from qrl.agents.ppo.config import PPOConfig
from qrl.agents.ppo.policy import ActorCritic, make_actor_critic
from qrl.agents.ppo.rollout import Batch, Rollout
from qrl.agents.ppo.train import make_train
from qrl.agents.ppo.update import METRICS, PPOState, make_update, ppo_loss

__all__ = ["METRICS", "ActorCritic", "Batch", "PPOConfig", "PPOState", "Rollout",
           "make_actor_critic", "make_train", "make_update", "ppo_loss"]
