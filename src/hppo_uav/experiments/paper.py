"""The paper's published figures (Wang et al. 2025, Processes 13(2), 357) that the reproduction's
tables and figures are set beside."""

from __future__ import annotations

PAPER_SUCCESS = {"hppo": {"paper-5": 0.80, "paper-10": 0.67, "paper-15": 0.58},
                 "ppo": {"paper-5": 0.58, "paper-10": 0.44, "paper-15": 0.40},
                 "sac": {"paper-5": 0.51, "paper-10": 0.39, "paper-15": 0.34},
                 "ddpg": {"paper-5": 0.42, "paper-10": 0.34, "paper-15": 0.24}}
"""Success rates of Tables 3-5."""

# Tables 3-5 beyond the success rates. Range as printed:
# the paper says "km", which no unit makes fit a 1 km arena, so it is shown but not compared.
PAPER_RANGE = {"hppo": {"paper-5": 96, "paper-10": 141, "paper-15": 147},
               "ppo": {"paper-5": 144, "paper-10": 189, "paper-15": 194},
               "sac": {"paper-5": 161, "paper-10": 216, "paper-15": 224},
               "ddpg": {"paper-5": 192, "paper-10": 237, "paper-15": 263}}
PAPER_FLIGHT_TIME_S = {"hppo": {"paper-5": 128, "paper-10": 188, "paper-15": 196},
                       "ppo": {"paper-5": 192, "paper-10": 252, "paper-15": 259},
                       "sac": {"paper-5": 216, "paper-10": 284, "paper-15": 297},
                       "ddpg": {"paper-5": 256, "paper-10": 316, "paper-15": 351}}
PAPER_COMPUTE_S = {"hppo": {"paper-5": 1.64, "paper-10": 2.44, "paper-15": 2.54},
                   "ppo": {"paper-5": 2.46, "paper-10": 3.19, "paper-15": 3.14},
                   "sac": {"paper-5": 5.75, "paper-10": 6.68, "paper-15": 7.49},
                   "ddpg": {"paper-5": 3.21, "paper-10": 3.82, "paper-15": 4.37}}
"""The paper's "average calculation time", not defined there; ours is the controller time per episode."""
PAPER_FINAL_RETURN = {"paper-5": {"hppo": 137, "ppo": 129, "ddpg": 110}, "paper-10": {"hppo": 120},
                      "paper-15": {"hppo": 120}}
"""The reward each curve of Figs. 9-11 settles at, where the paper's text states it (section 5.3)."""
PAPER_BEST_LR = 0.001
"""Fig. 8: "the learning rate is set at 0.001 ... rises the fastest ... the highest" (no values given)."""
PAPER_TEST_EPISODES = 100
