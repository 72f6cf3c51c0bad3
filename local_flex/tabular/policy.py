"""The tabular policy in the environment: local state -> mu level -> feasible decisions -> env action."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from local_flex.physics import aggregate
from local_flex.physics.windows import to_signed_action, to_unit_action
from local_flex.scenario.params import SystemParams
from local_flex.tabular.qtable import QTables

STATE_FEATURE = "grid_cost_position"
N_COST_BINS = 3
WINDOW = ("agents", "window")
LEVEL = ("agents", "level")


def state_index(tensordict: TensorDictBase, feature_index: int, n_bins: int = N_COST_BINS) -> torch.Tensor:
    """Grid cost level of the current step (its position in the day's range, ``n_bins`` bins), ``[B, n]``."""
    position = tensordict.get(("agents", "observation", "local"))[..., feature_index]
    return (position * n_bins).long().clamp(0, n_bins - 1)


def mu_breakpoints(tensordict: TensorDictBase, eta_charge: torch.Tensor, eta_discharge: torch.Tensor):
    w = tensordict.get(WINDOW)
    return aggregate.breakpoints(
        w.get("ev_delta_min_kwh"),
        w.get("ev_delta_max_kwh"),
        w.get("heat_min_kwh"),
        w.get("heat_max_kwh"),
        w.get("flex_min_kwh"),
        w.get("flex_max_kwh"),
        w.get("base_import_kwh"),
        w.get("ev_plugged"),
        eta_charge.to(w.get("heat_min_kwh")),
        eta_discharge.to(w.get("heat_min_kwh")),
    )


def action_for_mu(tensordict: TensorDictBase, mu: torch.Tensor, eta_charge, eta_discharge) -> torch.Tensor:
    """The env action ``[B, n, 3]`` whose translation gives the aggregated decisions of ``mu`` (``[B, n]``)."""
    w = tensordict.get(WINDOW)
    points, net_import = mu_breakpoints(tensordict, eta_charge, eta_discharge)
    d = aggregate.decisions_from_mu(mu, points, net_import)
    return torch.stack(
        [
            to_signed_action(d.ev_delta_kwh, w.get("ev_delta_min_kwh"), w.get("ev_delta_max_kwh")),
            to_unit_action(d.heat_kwh, w.get("heat_min_kwh"), w.get("heat_max_kwh")),
            to_unit_action(d.flex_served_kwh, w.get("flex_min_kwh"), w.get("flex_max_kwh")),
        ],
        -1,
    )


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
        homes = params.home_tensors(torch.float64)
        self.register_buffer("eta_charge", homes["eta_charge"])
        self.register_buffer("eta_discharge", homes["eta_discharge"])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = state_index(tensordict, self.feature_index)
        explore = exploration_type() in (ExplorationType.RANDOM, None)
        level = self.tables.act(state, self.epsilon if explore else 0.0, self.generator)
        mu = level.to(self.eta_charge.dtype) / (self.tables.n_levels - 1)
        tensordict.set(
            ("agents", "action"),
            action_for_mu(tensordict, mu, self.eta_charge, self.eta_discharge).to(
                tensordict.get(("agents", "observation", "local")).dtype
            ),
        )
        tensordict.set(LEVEL, level)
        return tensordict
