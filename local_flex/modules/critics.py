"""Critics: the shared per-agent critic Q_i(o_i, a_i) and the centralised critic of MADDPG."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, MultiAgentMLP

from local_flex.modules.actors import ACTION, OBS_FORECAST, OBS_LOCAL

CRITIC_INPUT = ("agents", "critic_input")
AGENT_VALUE = ("agents", "state_action_value")
JOINT_VALUE = "state_action_value"


class _ConcatObservationAction(nn.Module):
    """Flattened ``[forecast, local, action]`` of every home, ``[*B, n, C H + k + |a|]``."""

    def forward(self, forecast: torch.Tensor, local: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        n_lead = local.dim() - 1
        return torch.cat([forecast.flatten(n_lead), local, action.flatten(n_lead)], dim=-1)


def agent_input_size(n_channels: int, horizon: int, n_local: int, action_numel: int) -> int:
    return n_channels * horizon + n_local + action_numel


def make_agent_critic(
    n_agents: int, input_size: int, *, hidden: tuple[int, ...] = (500,), activation=nn.ReLU
) -> TensorDictSequential:
    """Per-agent critic with parameters shared by every home: ``Q_i(o_i, a_i)`` -> ``("agents", "state_action_value")``.

    Uses :class:`torchrl.modules.MultiAgentMLP` (``centralised=False, share_params=True``): its size does not
    depend on the number of homes.
    """
    concat = TensorDictModule(
        _ConcatObservationAction(), in_keys=[OBS_FORECAST, OBS_LOCAL, ACTION], out_keys=[CRITIC_INPUT]
    )
    mlp = MultiAgentMLP(
        n_agent_inputs=input_size,
        n_agent_outputs=1,
        n_agents=n_agents,
        centralised=False,
        share_params=True,
        num_cells=list(hidden),
        activation_class=activation,
    )
    return TensorDictSequential(concat, TensorDictModule(mlp, in_keys=[CRITIC_INPUT], out_keys=[AGENT_VALUE]))


class _JointInput(nn.Module):
    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([state, action.flatten(state.dim() - 1)], dim=-1)


def make_central_critic(
    state_size: int, joint_action_size: int, *, hidden: tuple[int, ...] = (500,), activation=nn.ReLU
) -> TensorDictSequential:
    """MADDPG's centralised critic ``Q(s, a_1, ..., a_n)`` -> ``"state_action_value"`` (one value per sample)."""
    joint = TensorDictModule(_JointInput(), in_keys=["state", ACTION], out_keys=["critic_input"])
    mlp = MLP(
        in_features=state_size + joint_action_size, out_features=1, num_cells=list(hidden), activation_class=activation
    )
    return TensorDictSequential(joint, TensorDictModule(mlp, in_keys=["critic_input"], out_keys=[JOINT_VALUE]))
