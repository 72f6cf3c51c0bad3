"""Critics: the shared per-agent critic Q_i(o_i, a_i), the centralised critic of MADDPG, and critic ensembles."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, MultiAgentMLP

from local_flex.modules.actors import ACTION, OBS_FORECAST, OBS_LOCAL
from local_flex.registry import Registry

CRITIC_INPUT = ("agents", "critic_input")
AGENT_VALUE = ("agents", "state_action_value")
JOINT_VALUE = "state_action_value"
CRITICS: Registry = Registry("model.critic")
"""Per-agent critics by name: ``f(n_homes, n_forecast, horizon, n_local, action_numel, hidden, channels, layers,
day_ahead) -> TensorDictModule`` writing ``("agents", "state_action_value")``. Registered at the end of the
module."""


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


class PlanCriticNet(nn.Module):
    """``Q_i(o_i, a_i)`` of a day plan as a sum over its hours: ``Q_i = sum_t q(x_{t-d..t+d})``.

    The day's reward is a sum of hourly costs, so the critic is one too: at every hour ``t`` it stacks the forecast
    ``[C]``, the plan's action ``[3]``, the plan's running sums up to ``t`` and from ``t`` to the end of the day
    (``[3]`` each, / ``T``: a storage device's state is what it did so far, and what it must still do), and the
    local scalars ``[k]``; ``layers`` ``Conv1d`` layers (kernel 3, ``channels`` wide, ReLU) read them and a 1x1
    convolution gives each hour's value; their sum is ``Q_i``. The same weights serve every hour and every home
    (how it learns against the dense critic: docs/results/learning.md).

    Args:
        n_channels: forecast channels ``C``.
        n_steps: hours of the plan ``T`` (the forecast's horizon).
        n_local: local scalars ``k``.
        channels: width of the convolutions.
        layers: convolutions before the per-hour value (receptive field ``2 layers + 1`` hours; the running sums
            carry the rest of the day).
    """

    def __init__(
        self, n_channels: int, n_steps: int, n_local: int, *, channels: int = 32, layers: int = 2, activation=nn.ReLU
    ):
        super().__init__()
        if layers < 1:
            raise ValueError(f"plan critic layers = {layers!r}: must be >= 1")
        self.n_steps = n_steps
        width = n_channels + 9 + n_local
        modules: list[nn.Module] = []
        for _ in range(layers):
            modules += [nn.Conv1d(width, channels, kernel_size=3, padding=1), activation()]
            width = channels
        modules.append(nn.Conv1d(width, 1, kernel_size=1))
        self.net = nn.Sequential(*modules)

    def features(self, forecast: torch.Tensor, local: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The per-hour inputs ``[N, C + 9 + k, T]`` (homes and samples flattened into ``N``)."""
        T = self.n_steps
        plan = action.reshape(-1, T, action.shape[-1]).transpose(1, 2)  # [N, 3, T]
        done = plan.cumsum(-1) / T
        to_do = plan.flip(-1).cumsum(-1).flip(-1) / T
        local = local.reshape(-1, local.shape[-1], 1).expand(-1, -1, T)
        return torch.cat([forecast.reshape(-1, *forecast.shape[-2:]), plan, done, to_do, local], dim=1)

    def forward(self, forecast: torch.Tensor, local: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        batch = local.shape[:-1]
        return self.net(self.features(forecast, local, action)).sum(-1).reshape(*batch, 1)


def make_plan_critic(
    n_channels: int, n_steps: int, n_local: int, *, channels: int = 32, layers: int = 2
) -> TensorDictModule:
    """The per-agent :class:`PlanCriticNet` (day-ahead) as a TensorDict module writing ``Q_i``."""
    net = PlanCriticNet(n_channels, n_steps, n_local, channels=channels, layers=layers)
    return TensorDictModule(net, in_keys=[OBS_FORECAST, OBS_LOCAL, ACTION], out_keys=[AGENT_VALUE])


class _JointInput(nn.Module):
    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([state, action.flatten(state.dim() - 1)], dim=-1)


def make_central_critic(
    state_size: int,
    joint_action_size: int,
    *,
    hidden: tuple[int, ...] = (500,),
    activation=nn.ReLU,
    state_key: str = "state",
) -> TensorDictSequential:
    """MADDPG's centralised critic ``Q(s, a_1, ..., a_n)`` -> ``"state_action_value"`` (one value per sample).

    Args:
        state_size: size of the state read at ``state_key``.
        joint_action_size: ``n * |a|``.
        hidden: dense widths.
        state_key: ``"state_full"`` (every home's observation; MADDPG's critic) or ``"state"`` (the mean over homes).
    """
    joint = TensorDictModule(_JointInput(), in_keys=[state_key, ACTION], out_keys=["critic_input"])
    mlp = MLP(
        in_features=state_size + joint_action_size, out_features=1, num_cells=list(hidden), activation_class=activation
    )
    return TensorDictSequential(joint, TensorDictModule(mlp, in_keys=["critic_input"], out_keys=[JOINT_VALUE]))


class CriticEnsemble(TensorDictModuleBase):
    """``K`` independent value networks on the same input (TD3's twin critics for ``K = 2``).

    Writes every member's value, stacked last, at ``all_key`` (``[*B, 1, K]``) and their minimum at ``value_key``
    (the clipped double-Q value TD3's targets use). Members run on shallow copies of the input, so their
    intermediate keys do not collide.

    Args:
        members: value networks writing ``value_key`` (``[*B, 1]``).
        value_key: the members' output (``"state_action_value"``, or the per-agent one for IDDPG).
        all_key: where the stacked values go (default: ``value_key`` with ``_all`` appended).
    """

    def __init__(self, members: list[TensorDictModuleBase], value_key=JOINT_VALUE, all_key=None):
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"a critic ensemble needs >= 2 members, got {len(members)}")
        self.members = nn.ModuleList(members)
        keys = []
        for member in members:
            keys += [k for k in member.in_keys if k not in keys]
        self.value_key = value_key
        if all_key is None:
            all_key = f"{value_key}_all" if isinstance(value_key, str) else (*value_key[:-1], f"{value_key[-1]}_all")
        self.all_key = all_key
        self.in_keys = keys
        self.out_keys = [value_key, all_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        values = []
        for member in self.members:
            out = member(tensordict.select(*member.in_keys, strict=False).copy())
            values.append(out.get(self.value_key))
        stacked = torch.stack(values, dim=-1)
        tensordict.set(self.all_key, stacked)
        tensordict.set(self.value_key, stacked.amin(-1))
        return tensordict


def _mlp_critic(n_homes, n_forecast, horizon, n_local, action_numel, hidden, channels, layers, day_ahead):
    return make_agent_critic(n_homes, agent_input_size(n_forecast, horizon, n_local, action_numel), hidden=hidden)


def _plan_critic(n_homes, n_forecast, horizon, n_local, action_numel, hidden, channels, layers, day_ahead):
    if not day_ahead:
        raise ValueError("model.critic = 'conv' reads a day plan: it needs mode = day_ahead")
    return make_plan_critic(n_forecast, horizon, n_local, channels=channels, layers=layers)


CRITICS.add("mlp", _mlp_critic)  # dense on the flattened observation and action
CRITICS.add("conv", _plan_critic)  # day-ahead: a sum over the plan's hours of a Conv1d (PlanCriticNet)
