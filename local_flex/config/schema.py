"""Structured configs from the library's own config dataclasses: one source for every default.

The library's parameter and config dataclasses (``SystemParams``, ``DataConfig``, ``AlgoConfig``, ...) hold every
default and validate their values. OmegaConf has no union types (a per-home value is a number *or* a list), so
:func:`structured` builds a twin of each: the same field names and defaults, every field typed ``Any``. Hydra then
refuses any key the twin does not have (``train.iteratons=5`` and ``+train.iteratons=5`` alike), and the
dataclass itself checks the values (:mod:`local_flex.config.validate`). :func:`field_docs` reads each field's
description from the class (an ``Attributes:`` section of its docstring, or a string right after the field), so
``--help`` describes every key without a second copy of the text.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import inspect
import textwrap
from functools import cache
from typing import Any


def plain(value: Any) -> Any:
    """Tuples as lists, recursively (OmegaConf's containers)."""
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def default_of(f: dataclasses.Field) -> Any:
    """The default value of a dataclass field (calling its factory)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


@cache
def structured(cls: type, exclude: tuple[str, ...] = ()) -> type:
    """The structured-config twin of the config dataclass ``cls`` (module docstring), without the fields ``exclude``."""
    fields = []
    for f in dataclasses.fields(cls):
        if f.name in exclude or not f.init:
            continue
        default = default_of(f)
        if dataclasses.is_dataclass(default):
            twin = structured(type(default))
            fields.append((f.name, twin, dataclasses.field(default_factory=twin)))
        elif isinstance(default, (tuple, list, dict)):
            value = plain(default)
            fields.append((f.name, Any, dataclasses.field(default_factory=lambda v=value: copy.deepcopy(v))))
        else:
            fields.append((f.name, Any, dataclasses.field(default=default)))
    twin = dataclasses.make_dataclass(f"{cls.__name__}Schema", fields)
    twin.__doc__ = f"Structured config of :class:`{cls.__module__}.{cls.__qualname__}` (every field typed Any)."
    twin.source = cls
    return twin


def _attributes_section(doc: str) -> dict[str, str]:
    """``name: text`` entries of a Google-style ``Attributes:`` section (continuation lines joined)."""
    out: dict[str, str] = {}
    lines = textwrap.dedent(doc).splitlines()
    inside, name, indent = False, None, None
    for line in lines:
        stripped = line.strip()
        if stripped == "Attributes:":
            inside, name, indent = True, None, None
            continue
        if not inside:
            continue
        if not stripped:
            continue
        current = len(line) - len(line.lstrip())
        if indent is None:
            indent = current
        if current < indent:
            break
        if current == indent and ":" in stripped:
            name, text = stripped.split(":", 1)
            name = name.split(" ")[0].strip()
            out[name] = text.strip()
        elif name is not None:
            out[name] += " " + stripped
    return out


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The description of each field of ``cls`` (module docstring), from it and its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        docs.update(_attributes_section(klass.__doc__ or ""))
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def keys_help(job: type, values: Any = None, width: int = 118) -> str:
    """Every key of a job's config with its value and description, one entry per key (for ``--help``).

    ``values``: the composed config (its values are shown; the schema's defaults where it has none).
    """
    from omegaconf import OmegaConf

    lines: list[str] = []

    def value_of(key: str, default: Any) -> Any:
        if values is None:
            return plain(default)
        found = OmegaConf.select(values, key, default=default, throw_on_missing=False)
        return OmegaConf.to_container(found, resolve=True) if OmegaConf.is_config(found) else found

    def visit(cls: type, prefix: str) -> None:
        source = getattr(cls, "source", cls)
        docs = field_docs(source)
        for f in dataclasses.fields(cls):
            default = default_of(f)
            key = f"{prefix}{f.name}"
            if dataclasses.is_dataclass(default):
                visit(type(default), key + ".")
                continue
            text = docs.get(f.name, "")
            head = f"  {key} = {value_of(key, default)!r}"
            lines.append(head if not text else f"{head}: {text}")

    visit(job, "")
    return "\n".join(textwrap.fill(line, width, subsequent_indent="      ") for line in lines)
