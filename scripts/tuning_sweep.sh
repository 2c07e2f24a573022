#!/usr/bin/env bash
# The tuning sweep of docs/tuning.md: PPO settings for flat PPO and for H-PPO's two levels, on
# paper-5 at the paper's budget (300k steps), each trial tested on 500 VALIDATION scenarios
# (seeds from 2^33: drawn like the training layouts, never the test set). Resumable.
#   bash scripts/tuning_sweep.sh            # about 1 hour on a free 2-core machine
#   bash scripts/tuning_sweep.sh --report   # only print the tables from results/tuning
# The sweep ran at commit 926de8b, whose defaults were the first ones (configs/first-defaults.yaml);
# every command below passes those first settings explicitly, so that it means the same at any later commit.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=results/tuning
T="python -m hppo_uav.experiments.targets --budget paper --scenarios paper-5 --episodes 500 --split validation"
FIRST="--set low.clip_vloss=true --set low.update_epochs=4 --set low.init_log_std=0.0"
B="low.clip_vloss=false,low.init_log_std=-1.0"
N="norm_reward=true,low.init_log_std=-1.0"
TUNED="$B,low.update_epochs=10"
if [ "${1:-}" != "--report" ]; then
  # Flat PPO, round 1: ten settings, seed 0.
  $T --algos ppo --seeds 0 --out $OUT/ppo-round1 $FIRST \
    --variant "nvc-ls1:$B" \
    --variant "nvc-ls1-e10:$TUNED" \
    --variant "nvc-ls1-e10-mb8:$TUNED,low.num_minibatches=8" \
    --variant "nvc-ls1-e10-lr1e3:$TUNED,low.learning_rate=0.001" \
    --variant "normrew-ls1:$N" \
    --variant "nvc-ls1-e10-ent:$TUNED,low.ent_coef=0.005" \
    --variant "nvc-ls1-e10-64x64:$TUNED,num_envs=64,num_steps=64" \
    --variant "nvc-ls1-e10-g099:$TUNED,low.gamma=0.99" \
    --variant "nvc-ls1-e10-kl:$TUNED,low.anneal_lr=false,low.target_kl=0.02"
  # Flat PPO, round 2: the first defaults and the three best of round 1 on three more seeds.
  # (normrew-ls1-e10 ran on seed 1 only: round 2 was cut there to leave the machine to the grid.)
  $T --algos ppo --seeds 1 2 3 --out $OUT/ppo-round2 $FIRST \
    --variant "nvc-ls1:$B" --variant "nvc-ls1-e10:$TUNED" --variant "normrew-ls1:$N"
  $T --algos ppo --seeds 1 --out $OUT/ppo-round2 $FIRST --tag normrew-ls1-e10 --set norm_reward=true \
    --set low.init_log_std=-1.0 --set low.update_epochs=10
  # H-PPO: the low level as tuned above, then the high level's own batch, epochs, entropy, std and rate.
  $T --algos hppo --seeds 0 --out $OUT/hppo-round1 $FIRST \
    --variant "lowT:$TUNED" \
    --variant "lowT-highnvc:$TUNED,high.clip_vloss=false" \
    --variant "lowT-high-e10mb1:$TUNED,high.update_epochs=10,high.num_minibatches=1" \
    --variant "lowT-high-ent:$TUNED,high.ent_coef=0.01" \
    --variant "lowT-high-ls1:$TUNED,high.init_log_std=-1.0" \
    --variant "lowT-high-lr1e3:$TUNED,high.learning_rate=0.001"
fi
python -m hppo_uav.experiments.targets --summarize $OUT/ppo-round1 $OUT/ppo-round2 $OUT/hppo-round1
