"""Shared decentralised actors: one network applied to every home's local observation.

The conv actor runs a 1-D convolution (kernel 3) over the forecast channels, then dense layers; the linear actor
(the ablation) feeds the flattened forecast to the dense layers directly. Both end in a :class:`TanhModule` built
from the environment's unbatched action spec, so the output fills the real action boxes
([-1, 1] battery, [0, 1] heating and flexible load).
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, TensorSpec
from torchrl.modules import MLP, TanhModule

from local_flex.registry import Registry

OBS_FORECAST = ("agents", "observation", "forecast")
OBS_LOCAL = ("agents", "observation", "local")
ACTOR_PARAM = ("agents", "param")
ACTION = ("agents", "action")
ACTORS: Registry = Registry("model.actor")
"""The actor's front end over the forecast, by name: ``f(n_channels, horizon, conv_channels) -> (module or None,
n_features)``; the dense layers follow."""
ACTORS.add(
    "conv",  # Conv1d (kernel 3) over the horizon, then dense: the paper's actor
    lambda n_channels, horizon, conv_channels: (
        nn.Sequential(nn.Conv1d(n_channels, conv_channels, kernel_size=3, padding=1), nn.ReLU()),
        conv_channels * horizon,
    ),
)
ACTORS.add("linear", lambda n_channels, horizon, conv_channels: (None, n_channels * horizon))  # the ablation


class LocalActorNet(nn.Module):
    """Maps one home's ``forecast [C, H]`` and ``local [k]`` to unbounded action parameters ``action_shape``.

    Any leading batch dimensions (slots, homes, samples) are kept; the same weights serve every home.

    Args:
        n_channels: forecast channels ``C``.
        horizon: forecast length ``H``.
        n_local: local scalars ``k``.
        action_shape: per-home action shape, ``(3,)`` hourly or ``(T, 3)`` day-ahead.
        kind: the front end over the forecast (:data:`ACTORS`): ``"conv"`` (Conv1d over the horizon, then dense)
            or ``"linear"`` (dense only).
        conv_channels: output channels of the convolution.
        hidden: widths of the dense hidden layers.
    """

    def __init__(
        self,
        n_channels: int,
        horizon: int,
        n_local: int,
        action_shape: tuple[int, ...],
        *,
        kind: str = "conv",
        conv_channels: int = 5,
        hidden: tuple[int, ...] = (500, 500),
    ):
        super().__init__()
        self.kind = kind
        self.action_shape = tuple(action_shape)
        self.conv, forecast_features = ACTORS.get(kind)(n_channels, horizon, conv_channels)
        features = forecast_features + n_local
        out = 1
        for d in self.action_shape:
            out *= d
        self.mlp = MLP(in_features=features, out_features=out, num_cells=list(hidden), activation_class=nn.ReLU)

    def forward(self, forecast: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        batch = forecast.shape[:-2]
        x = forecast.reshape(-1, *forecast.shape[-2:])
        if self.conv is not None:
            x = self.conv(x)
        features = torch.cat([x.flatten(1), local.reshape(x.shape[0], local.shape[-1])], dim=-1)
        return self.mlp(features).reshape(*batch, *self.action_shape)


def make_actor(
    action_spec_unbatched: TensorSpec,
    n_channels: int,
    horizon: int,
    n_local: int,
    *,
    kind: str = "conv",
    conv_channels: int = 5,
    hidden: tuple[int, ...] = (500, 500),
) -> TensorDictSequential:
    """The shared actor as a TensorDict module: local observation -> ``("agents", "action")`` in the box.

    Args:
        action_spec_unbatched: ``env.full_action_spec_unbatched[("agents", "action")]`` (shape ``[n, 3]`` or
            ``[n, T, 3]``); its bounds define the box.
        n_channels: forecast channels.
        horizon: forecast length.
        n_local: local scalars.
        kind: ``"conv"`` or ``"linear"``.
        conv_channels: convolution output channels.
        hidden: dense hidden widths.
    """
    net = LocalActorNet(
        n_channels,
        horizon,
        n_local,
        tuple(action_spec_unbatched.shape[1:]),
        kind=kind,
        conv_channels=conv_channels,
        hidden=hidden,
    )
    # Every home has the same box: a one-home spec broadcasts over any number of homes, so the actor (weights and
    # buffers) does not depend on the fleet size.
    low, high = action_spec_unbatched.space.low, action_spec_unbatched.space.high
    if not (bool((low == low[:1]).all()) and bool((high == high[:1]).all())):
        raise ValueError("the shared actor needs the same action box for every home")
    one_home = Bounded(
        low=low[:1].clone(), high=high[:1].clone(), shape=(1, *low.shape[1:]), dtype=low.dtype, device=low.device
    )
    return TensorDictSequential(
        TensorDictModule(net, in_keys=[OBS_FORECAST, OBS_LOCAL], out_keys=[ACTOR_PARAM]),
        TanhModule(in_keys=[ACTOR_PARAM], out_keys=[ACTION], spec=one_home),
    )
