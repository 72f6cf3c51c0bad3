"""Value checks of config dataclasses: each raises ``ValueError`` with one line naming ``group.key``, the value and
what is allowed (the configuration layer reports it as is).

Examples:
    >>> whole("train", "iterations", 0, 1)
    Traceback (most recent call last):
    ...
    ValueError: train.iterations = 0: must be a whole number >= 1
    >>> number("optim", "actor_lr", 1e-3, 0.0, strict=True)
"""

from __future__ import annotations

from collections.abc import Iterable


def whole(group: str, name: str, value, minimum: int, optional: bool = False) -> None:
    """``value`` is a whole number ``>= minimum`` (or ``None`` when ``optional``)."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        allowed = f"a whole number >= {minimum}" + (" (or null)" if optional else "")
        raise ValueError(f"{group}.{name} = {value!r}: must be {allowed}")


def number(
    group: str,
    name: str,
    value,
    low: float,
    high: float | None = None,
    *,
    strict: bool = False,
    optional: bool = False,
) -> None:
    """``value`` is a number in ``[low, high]`` (``(low, high]`` when ``strict``), or ``None`` when ``optional``."""
    if optional and value is None:
        return
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and value == value
    ok = ok and (value > low if strict else value >= low) and (high is None or value <= high)
    if not ok:
        left = "(" if strict else "["
        span = f"in {left}{low:g}, {high:g}]" if high is not None else f"{'>' if strict else '>='} {low:g}"
        raise ValueError(f"{group}.{name} = {value!r}: must be a number {span}" + (" (or null)" if optional else ""))


def choice(group: str, name: str, value, choices: Iterable[str]) -> None:
    """``value`` is one of ``choices``."""
    choices = list(choices)
    if value not in choices:
        raise ValueError(f"{group}.{name} = {value!r}: must be one of {choices}")


def flag(group: str, name: str, value) -> None:
    """``value`` is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ValueError(f"{group}.{name} = {value!r}: must be true or false")


def sizes(group: str, name: str, value, allow_empty: bool = False) -> None:
    """``value`` is a list of whole numbers >= 1 (layer widths)."""
    ok = isinstance(value, (tuple, list)) and (allow_empty or len(value) > 0)
    ok = ok and all(not isinstance(v, bool) and isinstance(v, int) and v >= 1 for v in value)
    if not ok:
        raise ValueError(
            f"{group}.{name} = {list(value) if isinstance(value, tuple) else value!r}: must be a "
            f"{'' if allow_empty else 'non-empty '}list of whole numbers >= 1"
        )


def text(group: str, name: str, value, optional: bool = False) -> None:
    """``value`` is a non-empty text (or ``None`` when ``optional``)."""
    if optional and value is None:
        return
    if not isinstance(value, str) or not value:
        raise ValueError(f"{group}.{name} = {value!r}: must be a non-empty text" + (" (or null)" if optional else ""))
