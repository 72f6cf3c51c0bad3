"""Imports flow one way: physics -> scenario -> envs -> {modules, objectives, optim} -> evaluation -> trainers."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "local_flex"

# package -> local_flex subpackages it must not import
FORBIDDEN = {
    "physics": {"scenario", "envs", "evaluation", "modules", "objectives", "optim", "reference", "tabular"},
    "scenario": {"envs", "evaluation", "modules", "objectives", "optim", "reference", "tabular"},
    "envs": {"evaluation", "modules", "objectives", "optim", "reference", "tabular"},
    "reference": {"physics", "envs", "evaluation", "modules", "objectives", "optim", "tabular"},
    "modules": {"evaluation", "objectives", "optim", "tabular"},
    "objectives": {"evaluation", "modules", "optim", "tabular"},
    "optim": {"evaluation", "modules", "objectives", "tabular"},
    # self-contained: wired in by a coupling stage, it may use physics only
    "network": {"scenario", "envs", "evaluation", "modules", "objectives", "optim", "reference", "tabular", "training"},
}
THIRD_PARTY_FORBIDDEN = {
    "physics": {"torchrl", "hydra", "omegaconf", "tensordict"},
    "network": {"torchrl", "hydra", "omegaconf", "tensordict"},
}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_import_direction(package):
    folder = PACKAGE / package
    if not folder.exists():
        pytest.skip(f"local_flex.{package} does not exist yet")
    for path in folder.rglob("*.py"):
        for name in imported_modules(path):
            parts = name.split(".")
            if parts[0] == "local_flex" and len(parts) > 1:
                assert parts[1] not in FORBIDDEN[package], f"{path.relative_to(PACKAGE)} imports {name}"
            assert parts[0] not in THIRD_PARTY_FORBIDDEN.get(package, set()), f"{path} imports {name}"
