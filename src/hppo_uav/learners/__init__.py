"""The learners' names and the shipped policies (SHIPPED_POLICIES, shipped_names, policy_path),
importable without torch (the command line's choices)."""

from pathlib import Path

ALGOS = ("hppo", "ppo")
"""Our own PPO core: H-PPO (two levels) and flat PPO (hppo_uav.learners.train)."""
SB3_ALGOS = ("sac", "ddpg", "sb3-ppo")
"""The Stable-Baselines3 baselines (hppo_uav.learners.baselines)."""
ALGO_NAMES = {"hppo": "H-PPO", "ppo": "PPO", "sac": "SAC", "ddpg": "DDPG", "sb3-ppo": "SB3 PPO",
              "planner": "planner", "reactive": "reactive"}
"""How each method is named to a reader (pages, tables, a policy's description)."""
SHIPPED_POLICIES = Path(__file__).resolve().parent.parent / "policies"
"""The shipped policies (NAME.json + NAME.safetensors), made by ``scripts/train_shipped.sh``: H-PPO
for each preset (paper-5, paper-10, paper-15) and the general policy (GENERAL_POLICY)."""
GENERAL_POLICY = "general"
"""The shipped policy that ``hppo-uav demo`` flies by default: one policy for every scenario."""


def shipped_names(presets_only: bool = False) -> list[str]:
    """The shipped policies' names; ``presets_only``: the per-preset H-PPO ones (all but GENERAL_POLICY),
    those that ``demo --policy hppo`` and ``replay shipped`` pick by the scenario's name."""
    return sorted(p.stem for p in SHIPPED_POLICIES.glob("*.json") if not (presets_only and p.stem == GENERAL_POLICY))


def policy_path(policy: str) -> str:
    """What the policy argument of evaluate and export (and ``demo --policy NAME``) names: a run
    folder or policy file as given, or a shipped policy's name (general, paper-5) as its file (a path
    that exists wins over a name). ``replay`` names its flyers by ``replays.resolve``."""
    if not Path(policy).exists() and (SHIPPED_POLICIES / f"{policy}.json").is_file():
        return str(SHIPPED_POLICIES / policy)
    return policy
