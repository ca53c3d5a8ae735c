#!/usr/bin/env bash
# Rebuild the committed result files under results/ from the run directories under runs/ (made by
# `asgard train`, see runs/queue.txt for the exact commands). Every figure comes from the project's own code.
set -euo pipefail
cd "$(dirname "$0")/.."
A=.venv/bin/asgard
R=${RUNS:-runs}
seeds() { local m=$1 s=$2; echo "$R/${m}_${s}_seed0,$R/${m}_${s}_seed1,$R/${m}_${s}_seed2"; }

# issue 4: Baseline-RL nominal curve and clean-mission success (100 random missions per seed)
$A curves --group "Baseline-RL=$(seeds baseline-rl nominal)" --out results/baseline_rl/nominal_curve \
  --title "Baseline-RL, nominal (no attacks)"
for s in 0 1 2; do
  $A eval "$R/baseline-rl_nominal_seed$s" --missions 100 --out "results/baseline_rl/eval_nominal_seed$s"
done
if [ -d "$R/sb3_nominal_seed0" ]; then
  $A curves --group "asgard PPO=$(seeds baseline-rl nominal)" --group "SB3 PPO=$R/sb3_nominal_seed0" \
    --out results/baseline_rl/sb3_parity --title "PPO parity: asgard vs Stable-Baselines3 (nominal)"
fi

# issue 5: Fig. 3 teacher halves, and the ASGARD teacher's monitor under each Table 1 attack
if [ -d "$R/asgard-teacher_nominal_seed0" ]; then
  $A curves --group "Baseline-RL=$(seeds baseline-rl nominal)" --group "ASGARD teacher=$(seeds asgard-teacher nominal)" \
    --out results/teachers/fig3a_nominal --title "Fig. 3a (teacher half): nominal"
fi
if [ -d "$R/asgard-teacher_attack-mix_seed0" ]; then
  $A curves --group "ASGARD teacher=$(seeds asgard-teacher attack-mix)" --group "ARMOR teacher=$(seeds armor-teacher attack-mix)" \
    --out results/teachers/fig3b_attack_mix --title "Fig. 3b (teacher half): Table 1 attack mix"
  for atk in pitch roll thrust gain all; do
    for m in asgard-teacher armor-teacher; do
      $A eval "$R/${m}_attack-mix_seed0" --missions 100 --attack "$atk" --out "results/teachers/eval_${m}_${atk}_seed0"
    done
  done
fi
