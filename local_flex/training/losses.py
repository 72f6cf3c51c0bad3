"""The losses the trainer can optimise, by name (``algo.loss``): each entry says how to build its value network, its
loss module, which keys the loss reads and how a batch is prepared for it (docs/training.md "Adding a loss").

The training loop knows none of the names: it asks :data:`LOSSES` for the entry and calls its parts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.objectives import LossModule

from local_flex.modules.critics import AGENT_VALUE, CRITICS, JOINT_VALUE, make_central_critic
from local_flex.modules.mixers import make_mixer
from local_flex.objectives.facmac import FACMACLoss
from local_flex.registry import Registry


def no_change(batch: TensorDictBase) -> TensorDictBase:
    """The batch hook of losses that read the batch as the replay gives it."""
    return batch


def add_agent_targets(batch: TensorDictBase) -> TensorDictBase:
    """Copy the shared reward and done flags to every home (``("next", "agents", k)``) for independent critics."""
    nxt = batch.get("next")
    agents = nxt.get("agents")
    n = agents.batch_size[-1]
    for key in ("reward", "done", "terminated"):
        value = nxt.get(key)
        agents.set(key, value.unsqueeze(-2).expand(*value.shape[:-1], n, value.shape[-1]))
    return batch


def facmac_loss(actor, value, algo, action_spec, bootstrap: bool = True) -> LossModule:
    """:class:`FACMACLoss` with every option of ``algo`` (hysteresis, supervised term, TD3 options); ``bootstrap``:
    whether any target bootstraps from a next state (not in day-ahead mode: no target networks then)."""
    return FACMACLoss(
        actor,
        value,
        hysteresis_beta=algo.hysteresis_beta,
        action_l2=algo.action_l2,
        supervised_coef=algo.supervised_coef,
        q_filter=algo.q_filter,
        loss_function=algo.loss_function,
        ensemble_actor=algo.ensemble_actor,
        target_policy_noise=algo.target_policy_noise,
        target_noise_clip=algo.target_noise_clip,
        action_spec=action_spec,
        bootstrap=bootstrap,
    )


@dataclass(frozen=True)
class LossEntry:
    """A loss of the trainer.

    Attributes:
        value: ``f(env, model, algo) -> module``: one value network (``model.n_critics`` of them form an ensemble).
        value_key: where the value network writes the value the loss regresses.
        make_loss: ``f(actor, value, algo, action_spec, bootstrap) -> LossModule`` (``bootstrap``: False where every
            transition ends its episode, day-ahead mode).
        keys: ``set_keys`` of the loss (e.g. the per-agent reward of independent critics).
        batch_hook: prepares a sampled batch for the loss.
        full_state: the value network reads ``state_full`` (every home's observation).
    """

    value: Callable[[Any, Any, Any], TensorDictModuleBase]
    value_key: Any = JOINT_VALUE
    make_loss: Callable[..., LossModule] = facmac_loss
    keys: dict = field(default_factory=dict)
    batch_hook: Callable[[TensorDictBase], TensorDictBase] = no_change
    full_state: bool = False


def agent_critic(env, model, algo) -> TensorDictModuleBase:
    """The shared per-agent critic ``Q_i(o_i, a_i)`` of ``model.critic`` (:data:`.CRITICS`)."""
    obs = env.observations
    action_numel = int(env.full_action_spec_unbatched["agents", "action"].shape[1:].numel())
    return CRITICS.get(model.critic)(
        env.n_homes,
        obs.n_forecast,
        obs.horizon,
        obs.n_local,
        action_numel,
        model.critic_hidden,
        model.critic_channels,
        model.critic_layers,
        env.mode == "day_ahead",
    )


def factored_critic(env, model, algo) -> TensorDictModuleBase:
    """FACMAC's factored critic: the per-agent critic, then the mixer on the global state (``Q_tot``)."""
    obs = env.observations
    mixer = make_mixer(
        model.mixer, obs.state_size, env.n_homes, embed_dim=model.mixer_embed_dim, hyper_hidden=model.hyper_hidden
    )
    return TensorDictSequential(agent_critic(env, model, algo), mixer)


def central_critic(env, model, algo) -> TensorDictModuleBase:
    """MADDPG's centralised critic on every home's observation (``state_full``) and the joint action."""
    obs = env.observations
    if not env.observation_config.full_state:
        raise ValueError("algo.loss = 'maddpg' needs observation.full_state = true (the critic's state)")
    action_numel = int(env.full_action_spec_unbatched["agents", "action"].shape[1:].numel())
    n = env.n_homes
    return make_central_critic(n * obs.state_size, n * action_numel, hidden=model.critic_hidden, state_key="state_full")


LOSSES: Registry[LossEntry] = Registry("algo.loss")
LOSSES.add("facmac", LossEntry(value=factored_critic))
LOSSES.add("maddpg", LossEntry(value=central_critic, full_state=True))
LOSSES.add(
    "iddpg",  # independent critics: every home's Q_i regresses the shared reward
    LossEntry(
        value=agent_critic,
        value_key=AGENT_VALUE,
        keys={
            "state_action_value": AGENT_VALUE,
            "reward": ("agents", "reward"),
            "done": ("agents", "done"),
            "terminated": ("agents", "terminated"),
        },
        batch_hook=add_agent_targets,
    ),
)
