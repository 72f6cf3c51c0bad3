"""The tabular policy in the environment: local state -> mu level -> feasible decisions -> env action."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from local_flex.envs.flex_env import state_and_windows
from local_flex.scenario.params import SystemParams
from local_flex.system import SystemModel, compile_system
from local_flex.tabular import aggregate
from local_flex.tabular.qtable import QTables

STATE_FEATURE = "grid_cost_position"
N_COST_BINS = 3
WINDOW = ("agents", "window")
LEVEL = ("agents", "level")


def state_index(tensordict: TensorDictBase, feature_index: int, n_bins: int = N_COST_BINS) -> torch.Tensor:
    """Grid cost level of the current step (its position in the day's range, ``n_bins`` bins), ``[B, n]``."""
    position = tensordict.get(("agents", "observation", "local"))[..., feature_index]
    return (position * n_bins).long().clamp(0, n_bins - 1)


def mu_breakpoints(model: SystemModel, tensordict: TensorDictBase):
    """The aggregate's breakpoints (decisions and net imports ``[B, n, 6]``) of the step in ``tensordict``."""
    _, windows = state_and_windows(model, tensordict)
    return aggregate.breakpoints(model, windows, model.constants_like(windows["base_import_kwh"]))


def action_for_mu(model: SystemModel, tensordict: TensorDictBase, mu: torch.Tensor) -> torch.Tensor:
    """The env action ``[B, n, A]`` whose translation gives the aggregated decisions of ``mu`` (``[B, n]``)."""
    _, windows = state_and_windows(model, tensordict)
    points, net_import = aggregate.breakpoints(model, windows, model.constants_like(windows["base_import_kwh"]))
    return model.to_action(aggregate.decisions_from_mu(mu, points, net_import), windows)


class TabularPolicy(TensorDictModuleBase):
    """Each home picks a mu level from its own Q-table (greedy when exploration is deterministic).

    Args:
        tables: the homes' Q-tables.
        params: the system's parameters (battery efficiencies for the aggregated map).
        feature_index: position of ``grid_cost_position`` in the local observation.
        epsilon: exploration probability in exploration mode.
        generator: generator of the exploration draws.
    """

    in_keys = [("agents", "observation", "local"), WINDOW]
    out_keys = [("agents", "action"), LEVEL]

    def __init__(
        self,
        tables: QTables,
        params: SystemParams,
        feature_index: int,
        epsilon: float = 0.1,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.tables, self.feature_index, self.epsilon = tables, feature_index, epsilon
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.model = compile_system(params)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = state_index(tensordict, self.feature_index)
        explore = exploration_type() in (ExplorationType.RANDOM, None)
        level = self.tables.act(state, self.epsilon if explore else 0.0, self.generator)
        mu = level.to(torch.float64) / (self.tables.n_levels - 1)
        local = tensordict.get(("agents", "observation", "local"))
        tensordict.set(("agents", "action"), action_for_mu(self.model, tensordict, mu).to(local.dtype))
        tensordict.set(LEVEL, level)
        return tensordict
