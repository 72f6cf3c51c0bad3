"""The residential energy system as a batched TorchRL environment.

``FlexEnv`` simulates ``B`` days (slots) of ``n`` homes at once. Every operation is vectorised over slots and
homes; only the day-ahead step loops over the ``T`` steps of a day. The home state travels in the TensorDict, so
``env.step`` can be called from any state a user puts there (counterfactuals, replays).

Keys (``B`` slots, ``n`` homes, ``C`` forecast channels, ``H`` horizon, ``k`` local features):

========================================  ====================  =============================================
key                                       shape                 meaning
========================================  ====================  =============================================
``("agents", "observation", "forecast")``  ``[B, n, C, H]``      public grid-cost forecast and own series
``("agents", "observation", "local")``     ``[B, n, k]``         own state / own parameters
``"state"``                                ``[B, C * H + k]``    mean over homes (for a mixer)
``"state_full"`` (optional)                ``[B, n * (C H + k)]`` every home's observation
``("agents", "action")``                   ``[B, n, 3]`` hourly, ``[B, n, T, 3]`` day-ahead
``"reward"``                               ``[B, 1]``            minus the system's cost of the step [GBP]
``"done"``, ``"terminated"``, ``"truncated"``  ``[B, 1]``          end of the day is ``terminated``
``("agents", "e_ev_kwh")`` etc.            ``[B, n]``            home state (hourly mode)
``("agents", "window", ...)``              ``[B, n]``            feasible windows of the step (hourly mode)
``("agents", "info", ...)``                ``[B, n]`` / ``[B, n, T]``  decisions and per-home costs
``("info", ...)``                          ``[B]`` / ``[B, T]``  system costs and substation import
``"step"``, ``"day_index"``                ``[B, 1]``            step of the day, day of the scenario pool
========================================  ====================  =============================================
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from local_flex.envs.day_tables import DayTables, build_day_tables
from local_flex.envs.observations import ObservationBuilder, ObservationConfig
from local_flex.envs.step import (
    Decisions,
    HomeState,
    HomeStep,
    SystemStep,
    Windows,
    apply_action,
    initial_state,
    step_costs,
    step_windows,
)
from local_flex.physics.costs import StepCosts
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import validate_scenario

MODES = ("hourly", "day_ahead")
DAY_SAMPLING = ("sequential", "random")
ACTION_LOW = (-1.0, 0.0, 0.0)
ACTION_HIGH = (1.0, 1.0, 1.0)
ACTION_NAMES = ("battery", "heating", "flexible_load")

STATE_KEYS = HomeState._fields
WINDOW_KEYS = Windows._fields
HOME_INFO_KEYS = (*Decisions._fields, "heat_conflict", "distribution_gbp", "storage_gbp")
SYSTEM_INFO_KEYS = (
    "grid_import_kwh",
    "grid_gbp",
    "bill_gbp",
    "emissions_gbp",
    "distribution_gbp",
    "storage_gbp",
)


class FlexEnv(EnvBase):
    """Batched environment of ``n`` homes under one substation, one day per episode (docs/environment.md).

    Args:
        scenario: the pool of days, a scenario TensorDict ``[days]`` (docs/scenarios.md).
        params: the system's parameters (:class:`~local_flex.scenario.params.SystemParams`).
        mode: ``"hourly"`` (one action per home per step, ``T`` steps a day) or ``"day_ahead"`` (one ``[T, 3]``
            plan per home, one step a day, reward = the day's total).
        batch_size: number of days simulated in parallel (slots); default: the pool size.
        day_sampling: ``"sequential"`` (slots take the pool's days in order, cycling) or ``"random"`` (uniform,
            from the env's own seeded generator).
        observation: the feature set (:class:`ObservationConfig`).
        log_info: emit the decisions and cost terms of each step under ``("agents", "info")`` and ``"info"``.
        dtype: float dtype of all tensors (``torch.float64`` for reference comparisons).
        device: where the tensors live (``"cuda"`` works).
        seed: seed of the day sampler.
    """

    batch_locked = True

    def __init__(
        self,
        scenario: TensorDictBase,
        params: SystemParams,
        *,
        mode: str = "hourly",
        batch_size: int | None = None,
        day_sampling: str = "sequential",
        observation: ObservationConfig | None = None,
        log_info: bool = True,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        seed: int = 0,
    ):
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r}: must be one of {MODES}")
        if day_sampling not in DAY_SAMPLING:
            raise ValueError(f"day_sampling = {day_sampling!r}: must be one of {DAY_SAMPLING}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype = {dtype}: must be torch.float32 or torch.float64")
        validate_scenario(scenario, params)
        tables = build_day_tables(scenario, params, dtype=dtype, device=device)
        slots = tables.n_days if batch_size is None else batch_size
        if isinstance(slots, bool) or not isinstance(slots, int) or slots < 1:
            raise ValueError(f"batch_size = {batch_size!r}: must be a whole number >= 1")
        super().__init__(device=device, batch_size=torch.Size([slots]))
        self.params = params
        self.mode = mode
        self.day_sampling = day_sampling
        self.log_info = log_info
        self.float_dtype = dtype
        self.tables: DayTables = tables
        self.observation_config = observation or ObservationConfig()
        self.observations = ObservationBuilder(tables, self.observation_config, mode, params.dt_h)
        self._rng = torch.Generator()
        self._cursor = 0
        self._make_specs()
        self.set_seed(seed)

    # ------------------------------------------------------------------ properties
    @property
    def n_homes(self) -> int:
        return self.tables.n_homes

    @property
    def n_steps(self) -> int:
        return self.tables.n_steps

    @property
    def n_days(self) -> int:
        """Days in the scenario pool."""
        return self.tables.n_days

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, T = self.batch_size[0], self.n_homes, self.n_steps
        dtype, device = self.float_dtype, self.device
        obs = self.observations
        day_ahead = self.mode == "day_ahead"
        agents = {
            "observation": Composite(
                forecast=Unbounded(shape=(b, n, obs.n_forecast, obs.horizon), dtype=dtype, device=device),
                local=Unbounded(shape=(b, n, obs.n_local), dtype=dtype, device=device),
                shape=(b, n),
                device=device,
            )
        }
        if not day_ahead:
            for key in STATE_KEYS:
                agents[key] = Unbounded(shape=(b, n), dtype=dtype, device=device)
            agents["window"] = Composite(
                {k: _leaf_spec((b, n), k, dtype, device) for k in WINDOW_KEYS}, shape=(b, n), device=device
            )
        root = {
            "state": Unbounded(shape=(b, obs.state_size), dtype=dtype, device=device),
            "step": Bounded(0, T, shape=(b, 1), dtype=torch.int64, device=device),
            "day_index": Bounded(0, self.n_days - 1, shape=(b, 1), dtype=torch.int64, device=device),
        }
        if self.observation_config.full_state:
            root["state_full"] = Unbounded(shape=(b, n * obs.state_size), dtype=dtype, device=device)
        if self.log_info:
            tail = (T,) if day_ahead else ()
            agents["info"] = Composite(
                {k: _leaf_spec((b, n, *tail), k, dtype, device) for k in HOME_INFO_KEYS},
                shape=(b, n),
                device=device,
            )
            root["info"] = Composite(
                {k: Unbounded(shape=(b, *tail), dtype=dtype, device=device) for k in SYSTEM_INFO_KEYS},
                shape=(b,),
                device=device,
            )
        self.observation_spec = Composite(
            agents=Composite(agents, shape=(b, n), device=device), **root, shape=(b,), device=device
        )
        action_shape = (b, n, T, 3) if day_ahead else (b, n, 3)
        low = torch.tensor(ACTION_LOW, dtype=dtype, device=device).expand(action_shape)
        high = torch.tensor(ACTION_HIGH, dtype=dtype, device=device).expand(action_shape)
        self.action_spec = Composite(
            agents=Composite(
                action=Bounded(low=low.clone(), high=high.clone(), shape=action_shape, dtype=dtype, device=device),
                shape=(b, n),
                device=device,
            ),
            shape=(b,),
            device=device,
        )
        self.reward_spec = Composite(reward=Unbounded(shape=(b, 1), dtype=dtype, device=device), shape=(b,))
        self.done_spec = Composite(
            {
                k: Categorical(2, shape=(b, 1), dtype=torch.bool, device=device)
                for k in ("done", "terminated", "truncated")
            },
            shape=(b,),
            device=device,
        )

    # ------------------------------------------------------------------ seeding and day sampling
    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(0 if seed is None else int(seed))
        self._cursor = 0

    def sampler_state(self) -> dict:
        """State of the day sampler (generator and cursor), for checkpoints."""
        return {"rng": self._rng.get_state(), "cursor": self._cursor}

    def load_sampler_state(self, state: dict) -> None:
        self._rng.set_state(state["rng"])
        self._cursor = int(state["cursor"])

    def _draw_days(self, count: int) -> torch.Tensor:
        if self.day_sampling == "random":
            days = torch.randint(self.n_days, (count,), generator=self._rng)
        else:
            days = (self._cursor + torch.arange(count)) % self.n_days
            self._cursor = (self._cursor + count) % self.n_days
        return days.to(self.device)

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.batch_size[0]
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or bool(mask.all()):
            day = self._draw_days(b)
        else:
            mask = mask.reshape(b)
            day = tensordict.get("day_index").reshape(b).clone()
            day[mask] = self._draw_days(int(mask.sum()))
        step = torch.zeros(b, dtype=torch.int64, device=self.device)
        state = initial_state(self.tables.constants, b)
        if self.mode == "day_ahead":
            return self._output(day, step, None, None, None, None, None)
        home = self._home_step(day, step)
        windows = step_windows(state, home, self.tables.constants)
        return self._output(day, step, state, windows, None, None, None, home.plugged)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action")).to(self.float_dtype)
        day = tensordict.get("day_index").reshape(-1)
        if self.mode == "day_ahead":
            return self._day_ahead_step(day, action)
        step = tensordict.get("step").reshape(-1)
        agents = tensordict.get("agents")
        state = HomeState(*(agents.get(k) for k in STATE_KEYS))
        window_td = agents.get("window")
        windows = Windows(*(window_td.get(k) for k in WINDOW_KEYS))
        home = self._home_step(day, step)
        system = SystemStep(*self.tables.system_rows(day, step).unbind(-1))
        next_state, decisions = apply_action(action, windows, state, home, self.tables.constants)
        cost = step_costs(decisions, home, system, self.params.grid)
        next_step = step + 1
        # After the last step the next windows are never used; the last step's data stands in for them.
        next_home = self._home_step(day, next_step.clamp(max=self.n_steps - 1))
        next_windows = step_windows(next_state, next_home, self.tables.constants)
        return self._output(day, next_step, next_state, next_windows, decisions, windows, cost, next_home.plugged)

    def _day_ahead_step(self, day: torch.Tensor, plan: torch.Tensor) -> TensorDictBase:
        b = day.shape[0]
        c = self.tables.constants
        actions = plan.permute(2, 0, 1, 3).contiguous()  # [T, B, n, 3]
        state = initial_state(c, b)
        per_step = []
        for t in range(self.n_steps):
            step = torch.full_like(day, t)
            home = self._home_step(day, step)
            windows = step_windows(state, home, c)
            state, decisions = apply_action(actions[t], windows, state, home, c)
            system = SystemStep(*self.tables.system_rows(day, step).unbind(-1))
            per_step.append((decisions, windows, step_costs(decisions, home, system, self.params.grid)))

        def stacked(kind, index):
            # Stacked time-major (contiguous writes), then viewed with time last.
            return kind(*(torch.stack(x, 0).movedim(0, -1) for x in zip(*(p[index] for p in per_step))))

        cost = stacked(StepCosts, 2)
        decisions, windows = (stacked(Decisions, 0), stacked(Windows, 1)) if self.log_info else (None, None)
        step = torch.full((b,), self.n_steps, dtype=torch.int64, device=self.device)
        return self._output(day, step, None, None, decisions, windows, cost)

    # ------------------------------------------------------------------ helpers
    def _home_step(self, day: torch.Tensor, step: torch.Tensor) -> HomeStep:
        return HomeStep(*self.tables.home_rows(day, step).unbind(1))

    def _output(
        self,
        day: torch.Tensor,
        step: torch.Tensor,
        state: HomeState | None,
        windows: Windows | None,
        decisions: Decisions | None,
        step_windows_used: Windows | None,
        cost: StepCosts | None,
        plugged: torch.Tensor | None = None,
    ) -> TensorDictBase:
        b, n = self.batch_size[0], self.n_homes
        obs = self.observations
        if self.mode == "day_ahead":
            observed = obs.observe(day, torch.zeros_like(day), obs.day_local(day))
        else:
            observed = obs.observe(day, step, obs.hourly_local(day, step, state, windows, plugged))
        agents = {
            "observation": TensorDict(
                {"forecast": observed.pop("forecast"), "local": observed.pop("local")}, batch_size=(b, n)
            )
        }
        if state is not None:
            agents.update(zip(STATE_KEYS, state))
            agents["window"] = TensorDict(dict(zip(WINDOW_KEYS, windows)), batch_size=(b, n))
        root = {**observed, "step": step.unsqueeze(-1), "day_index": day.unsqueeze(-1)}
        terminated = (step >= self.n_steps).unsqueeze(-1)
        root["terminated"] = terminated
        root["done"] = terminated.clone()
        root["truncated"] = torch.zeros_like(terminated)
        if cost is not None:
            root["reward"] = -cost.total_gbp.reshape(b, -1).sum(-1, keepdim=True)
        if self.log_info:
            agents["info"], root["info"] = self._info(decisions, step_windows_used, cost)
        root["agents"] = TensorDict(agents, batch_size=(b, n))
        return TensorDict(root, batch_size=(b,), device=self.device)

    def _info(
        self, decisions: Decisions | None, windows: Windows | None, cost: StepCosts | None
    ) -> tuple[TensorDict, TensorDict]:
        b, n = self.batch_size[0], self.n_homes
        if decisions is None:
            home_spec = self.observation_spec["agents", "info"]
            system_spec = self.observation_spec["info"]
            return home_spec.zero(), system_spec.zero()
        home = dict(zip(Decisions._fields, decisions))
        home["heat_conflict"] = windows.heat_conflict
        home["distribution_gbp"] = cost.home_distribution_gbp
        home["storage_gbp"] = cost.home_storage_gbp
        system = {
            "grid_import_kwh": decisions.p_net_kwh.sum(1),
            "grid_gbp": cost.grid_gbp,
            "bill_gbp": cost.bill_gbp,
            "emissions_gbp": cost.emissions_gbp,
            "distribution_gbp": cost.distribution_gbp,
            "storage_gbp": cost.storage_gbp,
        }
        return TensorDict(home, batch_size=(b, n)), TensorDict(system, batch_size=(b,))


def _leaf_spec(shape: Sequence[int], key: str, dtype: torch.dtype, device) -> Unbounded | Categorical:
    if key in ("heat_conflict", "ev_plugged"):
        return Categorical(2, shape=shape, dtype=torch.bool, device=device)
    return Unbounded(shape=shape, dtype=dtype, device=device)
