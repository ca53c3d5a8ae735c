#!/usr/bin/env bash
# Rebuild the committed result files under results/ from the run directories under runs/ (made by
# `asgard train`, see runs/queue.txt for the exact commands). Every figure comes from the project's own code.
set -euo pipefail
cd "$(dirname "$0")/.."
A=.venv/bin/asgard
R=${RUNS:-runs/v1}  # issue 4 runs (asgard train ..., before the crash penalty)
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

# issues 5-7: the reproduction (resumable; rerun to continue, --report-only to rebuild the report from what exists)
PAPER="--preset paper --seeds 3 --only table2 --only fig3a --only fig3b --only fig4 --only fig5 --only stealthy"
ZEROSHOT="--only zeroshot-pitch --only zeroshot-gain"
# REC: records of an earlier report (e.g. results/archive/paper_monitor_weight_1/records) whose cells and run curves
# are reused where their config hashes still match; without it everything is run
REC=${RECORDS:+--records $RECORDS}
# ALLOW_STALE=1: reuse runs, cells and records of another results version (legacy ones included; the report marks them)
STALE=${ALLOW_STALE:+--allow-stale}
$A reproduce $PAPER --workers 2 --no-progress $REC $STALE
$A reproduce --preset paper --seeds 1 $ZEROSHOT --workers 2 --no-progress $REC $STALE
$A reproduce $PAPER $ZEROSHOT --report-only --no-progress $STALE
