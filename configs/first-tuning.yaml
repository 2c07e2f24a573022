# The PPO settings of flat PPO and of H-PPO's low level chosen by the first round of the tuning sweep
# (docs/tuning.md; the defaults from 30f36c9 until the value-loss weight and the initial std were set
# as SB3's): the tuned grid of results/paper-first-tuning was trained with these.
#   hppo-uav train --algo ppo --scenario paper-5 --config configs/first-tuning.yaml
low:
  vf_coef: 0.5
  init_log_std: -1.0
