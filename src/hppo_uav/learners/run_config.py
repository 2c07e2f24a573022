"""A run's configuration from what a caller names: the algorithm, the scenario, the seed, the step
budget, a file of settings and ``KEY=VALUE`` pairs. The command line (``hppo-uav train``) and the
experiment grids (hppo_uav.experiments) both build their runs here; and the paper's budgets live here.

Importable without torch: the config classes are imported when a config is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hppo_uav.errors import UserError
from hppo_uav.learners import SB3_ALGOS

PAPER_BUDGETS = {"paper-5": 300_000, "paper-10": 480_000, "paper-15": 720_000}
"""Table 2's training rounds times T = 600 steps: env steps per preset at the paper's budget."""

DEFAULT_STEPS = 300_000
"""The budget of a scenario with no paper budget (a scenario file, the generator presets)."""

CONFIG_MAX_BYTES = 1 << 20
"""Largest settings file read (a whole TrainConfig is about 2 kB)."""


def resolved_scenario(scenario: str) -> str:
    """A preset name as given; a scenario file as its absolute path, so that the run finds it again
    from any folder (the policy also keeps the map itself)."""
    from hppo_uav.world.scenario import PRESETS

    path = Path(scenario)
    return str(path.resolve()) if scenario not in PRESETS and path.is_file() else scenario


def parse_value(text: str):
    """A ``--set`` value as YAML reads it (numbers, lists, booleans); text that is not YAML stays text."""
    import yaml

    from hppo_uav.settings import bracket_depth

    if bracket_depth(text) > 16:  # no setting nests deeper; deep text would only slow the parser down
        return text
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError):
        return text


def read_settings_file(path: Path, flag: str = "--config") -> dict:
    """A YAML file of settings as a mapping (safe_load); bad files are a UserError naming ``flag``."""
    import yaml

    size = path.stat().st_size if path.is_file() else 0
    if size > CONFIG_MAX_BYTES:
        raise UserError(f"{flag} {path}: {size:,} bytes, more than the {CONFIG_MAX_BYTES:,} a file of "
                        "settings may take")
    try:
        loaded = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise UserError(f"{flag} {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UserError(f"{flag} {path}: not a text file") from None
    except yaml.YAMLError as exc:
        raise UserError(f"{flag} {path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    except (RecursionError, ValueError):
        raise UserError(f"{flag} {path}: not a readable file of settings") from None
    if not isinstance(loaded, dict):
        raise UserError(f"{flag} {path}: expected a mapping of settings")
    return loaded


def train_config(algo: str, scenario: str, seed: int, steps: int | None = None, sets: Sequence[str] = (),
                 config: str | Path | None = None):
    """The run's configuration: a TrainConfig (hppo, ppo) or an SB3Config (sac, ddpg, sb3-ppo), checked.

    ``config``: a YAML file of settings read first; ``algo``, ``scenario``, ``seed`` and the step budget
    (``steps``, else the scenario's paper budget) override it; then each ``KEY=VALUE`` of ``sets``
    (dotted keys for nested groups, values as YAML reads them)."""
    data: dict = read_settings_file(Path(config)) if config is not None else {}
    data.update(algo=algo, scenario=scenario, seed=seed)
    data["total_steps"] = steps if steps is not None else PAPER_BUDGETS.get(scenario, DEFAULT_STEPS)
    for item in sets:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set {item!r}: expected KEY=VALUE")
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise UserError(f"--set {key}: {part} is not a group of settings")
        node[parts[-1]] = parse_value(value)
    if isinstance(data.get("scenario"), str):
        data["scenario"] = resolved_scenario(data["scenario"])
    if algo in SB3_ALGOS:
        from hppo_uav.learners.baselines import SB3Config

        cfg = SB3Config.from_dict(data, "train config")
    else:
        from hppo_uav.learners.train import TrainConfig

        cfg = TrainConfig.from_dict(data, "train config")
    cfg.check()
    return cfg
