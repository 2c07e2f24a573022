"""A run of a grid as one record: what to train, how to test it, where it lives.

A ``Job`` is frozen and typed. Where it crosses a process or Ray boundary it travels as the plain
dict of :meth:`Job.to_dict` (JSON types only) and is rebuilt with :meth:`Job.from_dict`, which
refuses unknown keys and wrong types; the runs' records (``failed.json``) use the same keys.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hppo_uav.errors import UserError

SPLITS = ("test", "validation")
"""Where a run is tested: the held-out test scenarios, or validation scenarios drawn like the
training layouts (tuning sweeps, which must never look at the test set)."""


@dataclass(frozen=True)
class Job:
    """One run of a grid: train (or, for a controller, nothing) and test on ``episodes`` scenarios."""

    algo: str
    """hppo, ppo, sac, ddpg, sb3-ppo, or a controller without training (planner, reactive)."""
    scenario: str
    """A preset name or a scenario file."""
    seed: int
    budget: str
    """The budget's name (smoke, paper, long, ...): part of the folder name."""
    steps: int
    """Training env steps (0 for a controller)."""
    episodes: int
    """Test episodes, on the seeds of ``split``."""
    dir: str
    """The run folder."""
    sets: tuple[str, ...] = ()
    """KEY=VALUE settings of the run (``--set``)."""
    tag: str = ""
    """The variant's name in folder names and tables ("" for none)."""
    threads: int = 1
    """Torch threads of the run."""
    experiment: str = "tables"
    """The reproduction's experiment the run belongs to (tables, lr_sweep, speed_sweep)."""
    value: float | None = None
    """The swept value of a sweep's run."""
    split: str = "test"
    """"test" or "validation" (``SPLITS``)."""
    shield: str = ""
    """Also test the trained run behind the safety shield with this check ("hold" or "recover";
    "" for none): a second record, ``eval-shield-CHECK.json``."""

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise UserError(f"job {self.name}: split must be one of {', '.join(SPLITS)}, got {self.split!r}")
        if self.shield not in ("", "hold", "recover"):
            raise UserError(f"job {self.name}: shield must be '', 'hold' or 'recover', got {self.shield!r}")
        object.__setattr__(self, "sets", tuple(self.sets))

    @property
    def name(self) -> str:
        """The run folder's name."""
        return Path(self.dir).name

    def to_dict(self) -> dict[str, Any]:
        """The job as plain JSON values (the settings under "set", as the runs' records name them)."""
        out = dataclasses.asdict(self)
        out["set"] = list(out.pop("sets"))
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Job:
        """Rebuild a job from :meth:`to_dict`'s values, each checked against its field's type."""
        values = dict(values)
        if "set" in values:
            values["sets"] = values.pop("set")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(fields))
        if unknown:
            raise UserError(f"job: unknown field {unknown[0]} (known: {', '.join(fields)})")
        kinds = {"str": str, "int": int, "tuple[str, ...]": (list, tuple), "float | None": (int, float, type(None))}
        for key, value in values.items():
            kind = kinds[str(fields[key].type)]
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                raise UserError(f"job: {key} has the wrong type ({type(value).__name__}: {value!r:.60})")
        if "value" in values and values["value"] is not None:
            values["value"] = float(values["value"])
        return cls(**values)


def run_dir(out: Path, algo: str, scenario: str, budget: str, seed: int, tag: str) -> Path:
    """The folder of a trained run: ALGO[-TAG]-SCENARIO-BUDGET-sSEED under ``out``."""
    return out / f"{algo}{'-' + tag if tag else ''}-{scenario}-{budget}-s{seed}"
