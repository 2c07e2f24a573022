"""The learners. Their names live here, importable without torch (the command line's choices)."""

from pathlib import Path

ALGOS = ("hppo", "ppo")
"""Our own PPO core: H-PPO (two levels) and flat PPO (hppo_uav.learners.train)."""
SB3_ALGOS = ("sac", "ddpg", "sb3-ppo")
"""The Stable-Baselines3 baselines (hppo_uav.learners.baselines)."""
SHIPPED_POLICIES = Path(__file__).resolve().parent.parent / "policies"
"""Trained H-PPO policies for the presets (NAME.json + NAME.safetensors), made by ``scripts/train_shipped.sh``."""
