# The PPO settings of flat PPO and of H-PPO's low level before the tuning sweep (docs/tuning.md):
# the first grid of results/paper-first-defaults was trained with these.
#   hppo-uav train --algo ppo --scenario paper-5 --config configs/first-defaults.yaml
low:
  clip_vloss: true
  update_epochs: 4
  init_log_std: 0.0
  vf_coef: 0.5
