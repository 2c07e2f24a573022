"""The package's layering: nothing below the command line imports it, and the CLI and the experiment
grids build a run's settings the same way, with one definition of the paper's budgets."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import hppo_uav

PACKAGE = Path(hppo_uav.__file__).resolve().parent


def _imported_modules(text: str, path: Path) -> set[str]:
    """Every module that source ``text`` at ``path`` imports (absolute names, relative imports resolved),
    including ``from pkg import name`` as ``pkg.name`` and ``importlib.import_module("...")`` strings."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    package = parts[:-1]  # the package a relative import starts from (a module's or an __init__'s own)
    found: set[str] = set()
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")):
            found.add(str(node.args[0].value))
    return found


def _imports_the_cli(modules: set[str]) -> bool:
    return any(m == "hppo_uav.cli" or m.startswith("hppo_uav.cli.") for m in modules)


def test_the_import_scan_sees_every_spelling_of_an_import_of_the_cli():
    where = PACKAGE / "experiments" / "probe.py"  # only a location, for the relative imports
    for text in ("import hppo_uav.cli", "from hppo_uav.cli import main", "from hppo_uav import cli",
                 "from .. import cli", "from ..cli import main", "importlib.import_module('hppo_uav.cli')",
                 "from hppo_uav.cli.common import positive", "from ..cli.train import run",
                 "import hppo_uav.cli.demo"):
        assert _imports_the_cli(_imported_modules(text, where)), text
    assert not _imports_the_cli(_imported_modules("from hppo_uav.learners import run_config\nfrom . import targets\n"
                                                  "import hppo_uav.client_probe", where))


def test_no_module_below_the_command_line_imports_it():
    cli = PACKAGE / "cli"
    assert (cli / "__init__.py").is_file() and len(list(cli.glob("*.py"))) > 3  # the scan below is not vacuous
    offenders = sorted(str(path.relative_to(PACKAGE.parent)) for path in PACKAGE.rglob("*.py")
                       if path != PACKAGE / "__main__.py" and cli not in path.parents
                       if _imports_the_cli(_imported_modules(path.read_text(), path)))
    assert offenders == [], f"modules importing hppo_uav.cli (only hppo_uav/__main__.py may): {offenders}"
    assert "hppo_uav.cli" in _imported_modules((PACKAGE / "__main__.py").read_text(), PACKAGE / "__main__.py")


def test_the_commands_import_only_the_cli_modules_below_them():
    """Inside the command line: the command modules use parser and common, never each other; only
    the package's __init__ (main) imports the commands."""
    cli = PACKAGE / "cli"
    shared = {"hppo_uav.cli.parser", "hppo_uav.cli.common"}
    for path in sorted(cli.glob("*.py")):
        if path.name in ("__init__.py", "__main__.py"):
            continue
        used = {m for m in _imported_modules(path.read_text(), path)
                if m == "hppo_uav.cli" or (m.startswith("hppo_uav.cli.") and m.count(".") == 2)}
        allowed = set() if path.stem in ("parser", "common") else shared
        assert used <= allowed, f"{path.name} imports {sorted(used - allowed)}"


def test_the_cli_and_the_grids_build_the_same_run_settings():
    from hppo_uav.cli.train import config_from_args
    from hppo_uav.experiments import grid, targets
    from hppo_uav.learners.run_config import PAPER_BUDGETS, train_config

    assert targets.BUDGETS["paper"] == PAPER_BUDGETS == {"paper-5": 300_000, "paper-10": 480_000, "paper-15": 720_000}
    assert grid.GRID_BUDGETS["paper"].steps == PAPER_BUDGETS
    sets = ["num_envs=4", "world.max_speed_mps=2e1", "subgoals.reach_bonus=0"]
    for algo in ("hppo", "ppo", "sac"):
        for scenario, steps in (("paper-10", None), ("paper-5", 4096)):
            ns = argparse.Namespace(config=None, algo=algo, scenario=scenario, seed=3, steps=steps,
                                    set=sets if algo == "hppo" else sets[:2])
            from_cli = config_from_args(ns)
            direct = train_config(algo, scenario, 3, steps, ns.set)
            assert from_cli == direct
            assert direct.total_steps == (steps or PAPER_BUDGETS[scenario])


def _private_uses(text: str) -> list[str]:
    """Another module's private names that source ``text`` uses: ``from hppo_uav.x import _name`` and
    ``module._name`` where ``module`` was imported from the package."""
    tree = ast.parse(text)
    modules: set[str] = set()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hppo_uav"):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{node.module}.{alias.name}")
                modules.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            modules.update(alias.asname or alias.name.split(".")[0] for alias in node.names
                           if alias.name.startswith("hppo_uav"))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in modules):
            found.append(f"{node.value.id}.{node.attr}")
    return found


def test_no_module_uses_another_modules_private_names():
    probe = ("from hppo_uav.world import physics\nfrom hppo_uav.controllers.planner import Planner, _threat_track\n"
             "physics._step_one(0)\nphysics.step_one(0)\n")
    assert _private_uses(probe) == ["hppo_uav.controllers.planner._threat_track", "physics._step_one"]
    offenders = {str(path.relative_to(PACKAGE.parent)): uses for path in sorted(PACKAGE.rglob("*.py"))
                 if (uses := _private_uses(path.read_text()))}
    assert offenders == {}, f"private names used across modules: {offenders}"
