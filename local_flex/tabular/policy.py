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

WINDOW = ("agents", "window")
LEVEL = ("agents", "level")
STATE_FEATURES = ("grid_cost_position", "time_of_day", "ev_energy")
"""Local features a tabular state may bin (model.md §13: the grid cost level, optionally more local features): the
grid cost's position in the day's range, the time of day and the EV's state of charge, each in [0, 1]."""


def state_index(tensordict: TensorDictBase, bins: tuple[int, ...]) -> torch.Tensor:
    """The tabular state ``[B, n]`` of the step: each local feature (in the order of the observation's local
    scalars, all in [0, 1]) cut into its number of equal bins, combined in mixed radix (the first feature varies
    slowest)."""
    local = tensordict.get(("agents", "observation", "local"))
    state = torch.zeros(local.shape[:-1], dtype=torch.long, device=local.device)
    for k, n_bins in enumerate(bins):
        state = state * n_bins + (local[..., k] * n_bins).long().clamp(0, n_bins - 1)
    return state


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
        bins: bins of each local feature of the observation (:func:`state_index`).
        epsilon: exploration probability in exploration mode.
        generator: generator of the exploration draws.
    """

    in_keys = [("agents", "observation", "local"), WINDOW]
    out_keys = [("agents", "action"), LEVEL]

    def __init__(
        self,
        tables: QTables,
        params: SystemParams,
        bins: tuple[int, ...],
        epsilon: float = 0.1,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.tables, self.bins, self.epsilon = tables, tuple(bins), epsilon
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.model = compile_system(params)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = state_index(tensordict, self.bins)
        explore = exploration_type() in (ExplorationType.RANDOM, None)
        level = self.tables.act(state, self.epsilon if explore else 0.0, self.generator)
        mu = level.to(torch.float64) / (self.tables.n_levels - 1)
        local = tensordict.get(("agents", "observation", "local"))
        tensordict.set(("agents", "action"), action_for_mu(self.model, tensordict, mu).to(local.dtype))
        tensordict.set(LEVEL, level)
        return tensordict
