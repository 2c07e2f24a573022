"""A curriculum of training layouts: stages of generators, each drawn for its share of the run's env steps.

``TrainConfig.curriculum`` holds the stages as text, ``SCENARIO:SHARE,SCENARIO:SHARE,...,SCENARIO``
(for example ``paper-5:0.3,paper-10:0.3,paper-15``: the first 30 % of the steps on paper-5, the next
30 % on paper-10, the rest on paper-15). A stage's scenario is a generator preset (``mixed``
included) or a generator YAML file. The env is built once, on the mixture of every stage's
generators (sized for the largest); the trainer moves from stage to stage by changing the
mixture's shares between resets (``ManeuverVectorEnv.set_generator_weights``), so an episode under
way when a stage ends finishes on its layout. docs/curriculum.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.world.scenario import GeneratorSpec, load_scenario, mixture

MAX_STAGES = 32


@dataclass(frozen=True)
class Curriculum:
    """The parsed stages: their generators and where each ends, as a fraction of the run's steps."""

    stages: tuple[GeneratorSpec, ...]
    ends: tuple[float, ...]
    """Stage j is drawn while the steps done / total_steps < ends[j]; the last end is 1."""

    @classmethod
    def parse(cls, text: str, where: str = "curriculum") -> Curriculum:
        """``SCENARIO:SHARE,...,SCENARIO[:SHARE]``; bad text is a UserError naming the stage."""
        items = [item.strip() for item in str(text).split(",")]
        if not text.strip() or any(not item for item in items):
            raise UserError(f"{where}: expected SCENARIO:SHARE,...,SCENARIO (e.g. paper-5:0.3,paper-10:0.3,"
                            f"paper-15), got {text!r}")
        if len(items) > MAX_STAGES:
            raise UserError(f"{where}: {len(items)} stages, more than {MAX_STAGES}")
        stages, shares = [], []
        for j, item in enumerate(items):
            name, sep, share_text = item.rpartition(":") if ":" in item else (item, "", "")
            if sep:
                try:
                    share = float(share_text)
                except ValueError:
                    raise UserError(f"{where}: stage {j + 1} ({item!r}): share {share_text!r} "
                                    "is not a number") from None
                if not (math.isfinite(share) and 0.0 < share <= 1.0):
                    raise UserError(f"{where}: stage {j + 1} ({item!r}): share must lie in (0, 1], got {share_text}")
            elif j < len(items) - 1:
                raise UserError(f"{where}: stage {j + 1} ({item!r}) needs a share (SCENARIO:SHARE); "
                                "only the last stage may leave it out")
            else:
                share = math.nan
            spec = load_scenario(name)
            if not isinstance(spec, GeneratorSpec):
                raise UserError(f"{where}: stage {j + 1} ({name}) is a fixed map; a curriculum draws from generators")
            stages.append(spec)
            shares.append(share)
        given = sum(s for s in shares if not math.isnan(s))
        if math.isnan(shares[-1]):
            if given >= 1.0:
                raise UserError(f"{where}: the shares of the first stages add up to {given:g}, leaving nothing "
                                "for the last")
            shares[-1] = 1.0 - given
        elif abs(given - 1.0) > 1e-9:
            raise UserError(f"{where}: the shares add up to {given:g}; they must add up to 1 when every stage has one")
        ends = tuple(float(e) for e in np.cumsum(shares))
        return cls(tuple(stages), (*ends[:-1], 1.0))

    def spec(self) -> GeneratorSpec:
        """The env's generator: the mixture of every stage (``ManeuverVectorEnv`` sizes its world for it)."""
        return mixture("curriculum", self.stages)

    def stage_at(self, fraction: float) -> int:
        """The stage drawn after this fraction of the run's steps."""
        return min(len(self.ends) - 1, int(np.searchsorted(self.ends, fraction, side="right")))

    def weights(self, stage: int) -> list[float]:
        """The mixture's leaf shares that draw stage ``stage`` alone (a stage may itself be a mixture)."""
        out: list[float] = []
        for j, spec in enumerate(self.stages):
            out += [share if j == stage else 0.0 for _, share in spec.leaves()]
        return out
