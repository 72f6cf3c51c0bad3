"""Per-home Q-tables, updated for a whole batch of days and homes at once."""

from __future__ import annotations

import torch


class QTables:
    """``Q[home, state, level]`` for every home (independent learners: no parameter is shared), with the number of
    updates of every cell.

    The greedy action of a state is the best of the levels *learned* there (updated at least once): the tables
    start at 0 and the rewards are costs, so an unvisited level would otherwise win every argmax. In a state with
    no learned level the greedy action is ``default_level`` (the level of the inflexible default, ``mu = 1``).

    Args:
        n_homes: number of homes.
        n_states: local states per home.
        n_levels: discrete levels of the aggregated action.
        default_level: the greedy action of a state where nothing was learned (default: the top level).
        device: where the tables live.
    """

    def __init__(self, n_homes: int, n_states: int, n_levels: int = 10, default_level: int | None = None, device="cpu"):
        self.q = torch.zeros(n_homes, n_states, n_levels, dtype=torch.float64, device=device)
        self.visits = torch.zeros(n_homes, n_states, n_levels, dtype=torch.int64, device=device)
        self.n_homes, self.n_states, self.n_levels = n_homes, n_states, n_levels
        self.default_level = n_levels - 1 if default_level is None else int(default_level)
        self._homes = torch.arange(n_homes, device=device)

    def values(self, state: torch.Tensor) -> torch.Tensor:
        """``Q[i, state[..., i], :]`` for states ``[*B, n]``: ``[*B, n, levels]``."""
        return self.q[self._homes, state]

    def learned_values(self, state: torch.Tensor) -> torch.Tensor:
        """:meth:`values` with the levels never updated in that state at ``-inf``."""
        values = self.values(state)
        return values.masked_fill(self.visits[self._homes, state] == 0, float("-inf"))

    def greedy(self, state: torch.Tensor) -> torch.Tensor:
        """The best learned level of each home's state (``default_level`` where none was learned)."""
        values = self.learned_values(state)
        best = values.argmax(-1)
        return torch.where(torch.isinf(values.max(-1).values), torch.full_like(best, self.default_level), best)

    def greedy_value(self, state: torch.Tensor) -> torch.Tensor:
        """The value of the greedy action (bootstrap targets; 0 where nothing was learned)."""
        values = self.learned_values(state).max(-1).values
        return torch.where(torch.isinf(values), torch.zeros_like(values), values)

    def act(self, state: torch.Tensor, epsilon: float, generator: torch.Generator) -> torch.Tensor:
        """Epsilon-greedy levels ``[*B, n]`` (draws from ``generator``)."""
        greedy = self.greedy(state)
        if epsilon <= 0:
            return greedy
        explore = torch.rand(state.shape, generator=generator, device="cpu").to(state.device) < epsilon
        random = torch.randint(self.n_levels, state.shape, generator=generator, device="cpu").to(state.device)
        return torch.where(explore, random, greedy)

    def update(
        self,
        state: torch.Tensor,
        level: torch.Tensor,
        target: torch.Tensor,
        learning_rate: float,
        hysteresis_beta: float | None = None,
    ) -> torch.Tensor:
        """Move ``Q[i, s, a]`` towards ``target`` (all ``[*B, n]``); returns the TD errors.

        Several days hitting the same cell average their (weighted) TD errors. With hysteresis, a negative TD error
        weighs ``hysteresis_beta`` instead of 1 (an optimistic learner).
        """
        homes = self._homes.expand_as(state)
        delta = target.to(self.q.dtype) - self.q[homes, state, level]
        weight = torch.ones_like(delta) if hysteresis_beta is None else torch.where(delta > 0, 1.0, hysteresis_beta)
        cell = (homes * self.n_states + state) * self.n_levels + level
        flat = self.q.view(-1)
        total = torch.zeros_like(flat).index_add_(0, cell.reshape(-1), (weight * delta).reshape(-1))
        count = torch.zeros_like(flat).index_add_(0, cell.reshape(-1), torch.ones_like(delta).reshape(-1))
        flat += learning_rate * total / count.clamp(min=1.0)
        self.visits.view(-1).add_(count.to(torch.int64))
        return delta

    def state_dict(self) -> dict:
        return {"q": self.q.clone(), "visits": self.visits.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.q.copy_(state["q"])
        self.visits.copy_(state["visits"])
