"""Choosing days: spread over the months of the data, seeded (held-out, validation and demonstration days)."""

from __future__ import annotations

import datetime as _dt

import torch
from tensordict import TensorDictBase

from local_flex.scenario import schema


def scenario_dates(scenario: TensorDictBase) -> list[_dt.date]:
    """The dates of a scenario's days (its ``date``; without one, consecutive days from its ``day_of_year``)."""
    if schema.DATE in scenario.keys():
        return [schema.date_of(c) for c in scenario.get(schema.DATE).tolist()]
    first = int(scenario.get(schema.DAY_OF_YEAR)[0])
    return [_dt.date(2021, 1, 1) + _dt.timedelta(days=first + d) for d in range(int(scenario.batch_size[0]))]


def stratified_days(dates: list[_dt.date], count: int, seed: int, among: list[int] | None = None) -> list[int]:
    """``count`` day indices spread as evenly as possible over the (year, month) groups of ``dates``, seeded.

    Months take turns (in a seeded order), each giving one of its days (a seeded draw) per turn, until ``count``
    days are chosen; so a year of data and ``count >= 12`` covers every month. Returned in date order.

    Args:
        dates: the days' dates.
        count: how many to choose (at most the candidates).
        seed: seed of the draws (a ``torch.Generator``).
        among: candidate indices (default: every day).

    Examples:
        >>> days = [_dt.date(2021, m, d) for m in (1, 2, 3) for d in (1, 2, 3, 4)]
        >>> sorted({days[i].month for i in stratified_days(days, 3, seed=0)})
        [1, 2, 3]
    """
    candidates = list(range(len(dates))) if among is None else list(among)
    if not 0 <= count <= len(candidates):
        raise ValueError(f"cannot choose {count} days among {len(candidates)}")
    g = torch.Generator().manual_seed(int(seed))
    groups: dict[tuple[int, int], list[int]] = {}
    for i in candidates:
        groups.setdefault((dates[i].year, dates[i].month), []).append(i)
    months = sorted(groups)
    months = [months[j] for j in torch.randperm(len(months), generator=g).tolist()]
    shuffled = {m: [groups[m][j] for j in torch.randperm(len(groups[m]), generator=g).tolist()] for m in months}
    chosen: list[int] = []
    turn = 0
    while len(chosen) < count:
        for m in months:
            if turn < len(shuffled[m]) and len(chosen) < count:
                chosen.append(shuffled[m][turn])
        turn += 1
    return sorted(chosen, key=lambda i: (dates[i], i))
