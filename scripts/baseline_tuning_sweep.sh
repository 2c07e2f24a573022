#!/usr/bin/env bash
# The baselines' share of the tuning sweep (docs/tuning.md): SB3 PPO, SAC and DDPG get the same
# round 1 as flat PPO had (ten settings each, seed 0, paper-5 at the paper's budget), each trial
# tested on the same 500 VALIDATION scenarios (seeds from 2^33, never the test set). Resumable.
#   bash scripts/baseline_tuning_sweep.sh [sb3-ppo|sac|ddpg ...]   # round 1; default: all three, in this order
#   bash scripts/baseline_tuning_sweep.sh sb3-ppo-round2 ...         # round 2 (also sac-round2, ddpg-round2):
#     as flat PPO's round 2, the first settings and the three best of round 1 on seeds 1-3
#   bash scripts/baseline_tuning_sweep.sh --report                 # only print the table from results/tuning
# One trial at a time (--workers 1): SAC and DDPG runs take 5-15 minutes each on this 2-core machine.
# THREADS=1 bash scripts/baseline_tuning_sweep.sh sac   # one thread per trial, when two sweeps share the cores
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=results/tuning
T="python -m hppo_uav.experiments.targets --budget paper --scenarios paper-5 --episodes 500 --split validation --workers 1 --threads ${THREADS:-2}"
R1="--seeds 0"
R2="--seeds 1 2 3"
ALGOS=("$@")
[ ${#ALGOS[@]} -eq 0 ] && ALGOS=(sb3-ppo sac ddpg)
if [ "${1:-}" != "--report" ]; then
  for a in "${ALGOS[@]}"; do
    case $a in
      sb3-ppo)  # SB3 PPO has no value clipping by default; its first settings are 4 epochs, log-std 0.
        $T $R1 --algos sb3-ppo --out $OUT/sb3-ppo-round1 \
          --variant "e10:n_epochs=10" \
          --variant "ls1:log_std_init=-1.0" \
          --variant "e10-ls1:n_epochs=10,log_std_init=-1.0" \
          --variant "normrew-ls1:norm_reward=true,log_std_init=-1.0" \
          --variant "normrew-e10-ls1:norm_reward=true,n_epochs=10,log_std_init=-1.0" \
          --variant "e10-ls1-lr1e3:n_epochs=10,log_std_init=-1.0,learning_rate=0.001" \
          --variant "e10-ls1-ent:n_epochs=10,log_std_init=-1.0,ent_coef=0.005" \
          --variant "e10-ls1-64x64:n_epochs=10,log_std_init=-1.0,num_envs=64,n_steps=64" \
          --variant "e10-ls1-mb8:n_epochs=10,log_std_init=-1.0,num_minibatches=8" ;;
      sac)
        $T $R1 --algos sac --out $OUT/sac-round1 \
          --variant "lr1e3:learning_rate=0.001" \
          --variant "b512:batch_size=512" \
          --variant "g0995:gamma=0.995" \
          --variant "normrew:norm_reward=true" \
          --variant "tau01:tau=0.01" \
          --variant "utd2:gradient_steps=2" \
          --variant "start5k:learning_starts=5000" \
          --variant "envs8:num_envs=8" \
          --variant "rs1:reward_scale=1.0" ;;
      ddpg)
        $T $R1 --algos ddpg --out $OUT/ddpg-round1 \
          --variant "noise03:action_noise_std=0.3" \
          --variant "noise02:action_noise_std=0.2" \
          --variant "lr1e3:learning_rate=0.001" \
          --variant "b512:batch_size=512" \
          --variant "g0995:gamma=0.995" \
          --variant "normrew:norm_reward=true" \
          --variant "tau01:tau=0.01" \
          --variant "utd2:gradient_steps=2" \
          --variant "start5k:learning_starts=5000" ;;
      sb3-ppo-round2)  # round 1's best: e10-ls1-mb8 84.8 %, e10 84.2 %, e10-ls1-ent 82.6 %
        $T $R2 --algos sb3-ppo --out $OUT/sb3-ppo-round2 \
          --variant "e10-ls1-mb8:n_epochs=10,log_std_init=-1.0,num_minibatches=8" \
          --variant "e10:n_epochs=10" \
          --variant "e10-ls1-ent:n_epochs=10,log_std_init=-1.0,ent_coef=0.005" ;;
      ddpg-round2)  # round 1's best: start5k 82.6 %, noise02 76.0 %, lr1e3 74.0 %
        $T $R2 --algos ddpg --out $OUT/ddpg-round2 \
          --variant "start5k:learning_starts=5000" \
          --variant "noise02:action_noise_std=0.2" \
          --variant "lr1e3:learning_rate=0.001" ;;
      sac-round2)  # round 1's best: b512 89.6 %, tau01 89.4 %, envs8 88.8 % (tied with g0995, whose flights took 169 s)
        $T $R2 --algos sac --out $OUT/sac-round2 \
          --variant "b512:batch_size=512" \
          --variant "tau01:tau=0.01" \
          --variant "envs8:num_envs=8" ;;
      *) echo "baseline_tuning_sweep.sh: unknown learner $a (sb3-ppo, sac, ddpg, sb3-ppo-round2, sac-round2, ddpg-round2)" >&2; exit 2 ;;
    esac
  done
fi
ROUNDS=()
for d in sb3-ppo-round1 sb3-ppo-round2 sac-round1 sac-round2 ddpg-round1 ddpg-round2; do
  [ -d $OUT/$d ] && ROUNDS+=($OUT/$d)
done
python -m hppo_uav.experiments.targets --summarize "${ROUNDS[@]}"
