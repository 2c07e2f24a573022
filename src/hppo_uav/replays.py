"""Who flies a replay page, and the pages of ``hppo-uav replay`` and ``evaluate --replay``.

A flyer is named by one word (docs/replay.md):

- ``planner`` or ``reactive``: the controllers without learning (``hppo_uav.controllers``);
- a run folder or a policy / checkpoint file (``.json`` or ``.safetensors``);
- ``shipped``: the shipped H-PPO policy of the scenario; or a shipped policy's name (``paper-5``, ...,
  ``general``: the general policy that ``hppo-uav demo`` flies by default).

A path that exists wins over a word. All of them fly the same held-out test scenario (test seed
``2^32 + K``, as ``evaluate --seed K`` numbers them), and the page (``viz.replay``) overlays them.
Policies fly in the world they were trained in, the controllers in the default world, as in ``evaluate``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hppo_uav.controllers import BASELINES
from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.errors import UserError
from hppo_uav.evaluation import TEST_SEED_BASE, policy_env
from hppo_uav.learners import ALGO_NAMES, SHIPPED_POLICIES, shipped_names
from hppo_uav.rollout import Controller, fly
from hppo_uav.viz.replay import ReplayFlight, save_replay

FAILURES = ("collision", "out_of_bounds", "timeout")
"""The endings ``evaluate --replay`` writes a page for (the first test episode of each)."""


@dataclass(frozen=True)
class Flyer:
    """A resolved name: what flies, and how the page calls it."""

    name: str
    """The word it was given by."""
    label: str
    policy: Any = None
    """A TrainedPolicy, or None for a controller without learning (``name`` is then its word)."""

    @property
    def default_scenario(self) -> str | None:
        return self.policy.scenario if self.policy is not None else None

    def env_and_controller(self, scenario: str) -> tuple[ManeuverEnv, Controller]:
        if self.policy is not None:
            return policy_env(self.policy, scenario), self.policy
        from hppo_uav.controllers import baseline_controller

        env = ManeuverEnv(scenario)
        return env, baseline_controller(self.name, env)


def resolve(word: str, scenario: str | None) -> Flyer:
    """The flyer a word names (see the module docstring); a UserError naming the word otherwise."""
    from hppo_uav.learners.policy import TrainedPolicy

    word = word.strip()
    if not word:
        raise UserError("an empty name of a policy or controller (check the commas of --compare)")
    if Path(word).exists():
        policy = TrainedPolicy.load(word)
        return Flyer(word, f"{ALGO_NAMES.get(policy.algo, policy.algo)} ({word})", policy)
    if word in BASELINES:
        return Flyer(word, {"planner": "planner (full knowledge)", "reactive": "reactive (potential field)"}[word])
    # "shipped" names the scenario's H-PPO policy; a shipped policy's own name, any of them
    shipped = shipped_names(presets_only=word == "shipped")
    name = (Path(scenario).stem if scenario else "paper-5") if word == "shipped" else word
    if name in shipped and (word == "shipped" or not Path(word).suffix):
        policy = TrainedPolicy.load(SHIPPED_POLICIES / name)
        return Flyer(word, f"{ALGO_NAMES.get(policy.algo, policy.algo)} (shipped {name})", policy)
    if word == "shipped":
        raise UserError(f"shipped: no shipped policy for scenario {name!r} (shipped: {', '.join(shipped)})")
    raise UserError(f"{word}: not a run folder or policy file, nor one of {', '.join(BASELINES)}, shipped, "
                    f"or a shipped policy ({', '.join(shipped)})")


def fly_replay(flyer: Flyer, scenario: str, seed: int) -> ReplayFlight:
    """Fly one flyer on test seed ``2^32 + seed`` of the scenario."""
    env, controller = flyer.env_and_controller(scenario)
    return record(env, controller, flyer.label, seed)


def record(env: ManeuverEnv, controller: Controller, label: str, seed: int) -> ReplayFlight:
    """Fly a controller on test seed ``2^32 + seed`` of env's scenario, with the planner's plan if any."""
    flight = fly(env, controller, seed=TEST_SEED_BASE + seed)
    plans = getattr(controller, "plans", None)
    plan = None
    if plans:
        p = plans[-1]
        plan = {"found": bool(p.found), "length_m": round(p.length_m, 1) if p.found else None,
                "compute_ms": round(1e3 * p.compute_s, 1)}
    return ReplayFlight(label, flight, plan)


def _title(entries: list[ReplayFlight], scenario: str, seed: int) -> tuple[str, str]:
    title = f"{entries[0].label} on {scenario}, test seed {seed}"
    subtitle = (f"Held-out test scenario 2^32 + {seed} (as evaluate --seed {seed} numbers it); "
                + "; ".join(f"{e.label}: {e.flight.event.replace('_', ' ')} after {e.flight.flight_time_s:.0f} s"
                            for e in entries))
    return title, subtitle


def write_page(entries: list[ReplayFlight], scenario: str, seed: int, out: str | Path) -> Path:
    title, subtitle = _title(entries, scenario, seed)
    try:
        return save_replay(entries, out, title, subtitle)
    except ValueError as exc:  # flights of different scenarios
        raise UserError(f"cannot overlay these flights: {exc}") from None


def replay(who: str, scenario: str | None, seed: int, compare: str | None, out: str | Path) -> tuple[Path, list]:
    """``hppo-uav replay``: resolve every name first (nothing is flown or written on bad input),
    fly each on the one test scenario, write the page. Returns the page and its flights."""
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise UserError(f"--out {out}: must end in .html")
    if out.exists() and out.is_dir():
        raise UserError(f"--out {out}: is a folder")
    if seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    words = [w.strip() for w in [who, *(compare.split(",") if compare is not None else [])]]
    if not all(words):
        raise UserError("an empty name of a policy or controller (check the commas of --compare)")
    if len(set(words)) != len(words):
        raise UserError("a policy or controller is named twice (in RUN_OR_POLICY and --compare)")
    first = resolve(words[0], scenario)
    scenario = scenario or first.default_scenario or "paper-5"
    flyers = [first, *(resolve(w, scenario) for w in words[1:])]
    entries = [fly_replay(f, scenario, seed) for f in flyers]
    return write_page(entries, scenario, seed, out), entries


def failure_pages(env: ManeuverEnv, controller: Controller, label: str, events: list[str], seed: int,
                  folder: str | Path) -> list[Path]:
    """``evaluate --replay``: a page for the first test episode that ended in each failure
    (``FAILURES``), given the evaluation's per-episode events from test seed ``seed`` on. The page
    is named after the ending and the test seed, e.g. ``collision-seed17.html``."""
    folder = Path(folder)
    written = []
    for kind in FAILURES:
        if kind not in events:
            continue
        j = seed + events.index(kind)
        entry = record(env, controller, label, j)
        if entry.flight.event != kind:  # a controller that does not fly the same twice
            raise RuntimeError(f"test seed {j} ended in {entry.flight.event} when flown again, not {kind}")
        written.append(write_page([entry], env.scenario.name, j, folder / f"{kind}-seed{j}.html"))
    return written
