#!/usr/bin/env bash
# The paper's comparison (Table 1) on phantoms: the six configurations trained on the same
# 40/10/38 split, then evaluated on the 38 test cases with paired t-tests.
#
#   scripts/experiment.sh [OUT]        (default out/experiment)
#
# Scale (override with the environment): 64^3 images, U-Net base BASE filters (default 8;
# the paper's is 16), STEPS Adam steps per configuration (default 3600 = 90 epochs of the 40
# training cases), the learning rate 1e-4 for the first LR_DROP steps (default 3000) and 1e-5
# after them (LR_DROP=0: the paper's constant 1e-4 throughout), everything else as the paper /
# the authors' code (batch 1, B-spline augmentation p = 0.9, control-point spacing 3, 7
# squarings, 10k/3k points).
# The U-Net configurations and the GCN configurations run as two concurrent streams of one
# thread each (JOBS=1 runs them one after the other); on this 2-vCPU machine a stream does a
# step in 0.76-0.9 s (a configuration of 3600 steps took 54 min with its validation), so the
# six take about 2.7 x STEPS s (2 h 45 min at 3600); BENDING_EXTRA="10 100 300 1000" adds
# two rounds (4 h 30 min in all).
# Results and caveats: docs/experiment.md.
# The regularizer weights: LAMBDA_WARAP / LAMBDA_ARAP (paper: 5), LAMBDA_BENDING, and the geo
# baseline's edge / Laplacian / normal weights (the authors' 10 / 1 / 1).
# BENDING_EXTRA="10 100 300 1000" adds U-Net + bending runs at those lambdas
# (OUT/unet_bending10, ...), shared out between the two streams, and evaluates them against
# LAMBDA_BENDING.
# Re-running continues unfinished runs bit-exactly (train --resume) and skips finished ones.
#
# PRESETS=1: the authors' six configurations instead (train --preset unet-bending, ...,
# gcn-warap: the open template deformed and ARAP's rest shape, their lambdas, control
# spacings, softmax bases, geo weights, loss forms, augmentation, 10 squarings; the
# departures table of docs/experiment.md), in OUT/<preset> (default OUT out/experiment_presets),
# at BASE filters and STEPS steps with the authors' constant lr unless LR_DROP is set (default
# 0 here); the LAMBDA_* settings do not apply. Each wARAP run's log.csv counts, per step, the
# samples whose alpha is between 0.1 and 0.9 (column alpha_mixed): the script prints how often.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESETS=${PRESETS:-0}
OUT=${1:-$([ "$PRESETS" = 1 ] && echo out/experiment_presets || echo out/experiment)}
STEPS=${STEPS:-3600}
LR_DROP=${LR_DROP:-$([ "$PRESETS" = 1 ] && echo 0 || echo 3000)}
BASE=${BASE:-8}
SEED=${SEED:-1}
JOBS=${JOBS:-2}
LAMBDA_WARAP=${LAMBDA_WARAP:-5}
LAMBDA_ARAP=${LAMBDA_ARAP:-5}
LAMBDA_BENDING=${LAMBDA_BENDING:-1}
BENDING_EXTRA=${BENDING_EXTRA:-}
export OPENBLAS_NUM_THREADS=1 OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
make -j2 bin/valve >/dev/null
[ -f "$OUT/data/manifest.json" ] || bin/valve phantoms --out "$OUT/data" --n 88 --seed "$SEED"
threads=$((JOBS > 1 ? 1 : 0))
train() { # model reg lambda [run-name suffix]
  local run="$OUT/$1_$2${4:-}"
  if [ -f "$run/last.safetensors" ]; then
    bin/valve train --data "$OUT/data" --out "$run" --resume --max-steps "$STEPS" \
      --lr-drop-step "$LR_DROP" --threads "$threads" --quiet
  else
    bin/valve train --data "$OUT/data" --out "$run" --model "$1" --reg "$2" --lambda "$3" \
      --base-filters "$BASE" --max-steps "$STEPS" --lr-drop-step "$LR_DROP" --seed "$SEED" \
      --threads "$threads" --quiet
  fi
}
bending_extra() { # stream (0 or 1): every other lambda of BENDING_EXTRA
  local i=0 l
  for l in $BENDING_EXTRA; do
    [ $((i++ % 2)) = "$1" ] && train unet bending "$l" "$l"
  done
  return 0
}
preset() { # NAME: the authors' configuration; resumed with its stored settings
  local run="$OUT/$1"
  if [ -f "$run/last.safetensors" ]; then
    bin/valve train --data "$OUT/data" --out "$run" --resume --max-steps "$STEPS" \
      --lr-drop-step "$LR_DROP" --threads "$threads" --quiet
  else
    bin/valve train --data "$OUT/data" --out "$run" --preset "$1" --base-filters "$BASE" \
      --max-steps "$STEPS" --lr-drop-step "$LR_DROP" --seed "$SEED" --threads "$threads" --quiet
  fi
}
unet_runs() {
  if [ "$PRESETS" = 1 ]; then preset unet-bending; preset unet-arap; preset unet-warap; return; fi
  train unet bending "$LAMBDA_BENDING"
  train unet arap "$LAMBDA_ARAP"
  train unet warap "$LAMBDA_WARAP"
  bending_extra 0
}
gcn_runs() {
  if [ "$PRESETS" = 1 ]; then preset gcn-geo; preset gcn-arap; preset gcn-warap; return; fi
  train gcn geo 1
  train gcn arap "$LAMBDA_ARAP"
  train gcn warap "$LAMBDA_WARAP"
  bending_extra 1
}
if [ "$JOBS" -gt 1 ]; then
  unet_runs > "$OUT/unet_runs.log" 2>&1 & u=$!
  gcn_runs > "$OUT/gcn_runs.log" 2>&1 & g=$!
  wait "$u" || { echo "U-Net runs failed: $OUT/unet_runs.log" >&2; exit 1; }
  wait "$g" || { echo "GCN runs failed: $OUT/gcn_runs.log" >&2; exit 1; }
else
  unet_runs
  gcn_runs
fi
m() { # labels: unet+warap, ...
  local d="$OUT/$1_$2"
  [ "$PRESETS" = 1 ] && d="$OUT/$1-$2"
  echo "--model $d/best.safetensors=$1+$2"
}
if [ "$PRESETS" = 1 ]; then # how often wARAP's weights mix the two rest shapes
  for r in unet-warap gcn-warap; do
    awk -F, -v r="$r" 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "alpha_mixed") c = i; next }
      { n += 1; s += $c } END { printf "%s: alpha in (0.1, 0.9) in %d samples over %d steps (%.2f %%)\n", r, s, n, n ? 100 * s / n : 0 }' \
      "$OUT/$r/log.csv"
  done | tee "$OUT/alpha_mixed.txt"
fi
# p-values against the baseline (*), then against plain ARAP (dagger), per strategy
bin/valve eval --data "$OUT/data" --out "$OUT/eval_unet_vs_baseline" $(m unet bending) \
  $(m unet arap) $(m unet warap)
bin/valve eval --data "$OUT/data" --out "$OUT/eval_unet_vs_arap" $(m unet arap) $(m unet warap)
bin/valve eval --data "$OUT/data" --out "$OUT/eval_gcn_vs_baseline" $(m gcn geo) \
  $(m gcn arap) $(m gcn warap)
bin/valve eval --data "$OUT/data" --out "$OUT/eval_gcn_vs_arap" $(m gcn arap) $(m gcn warap)
if [ -n "$BENDING_EXTRA" ]; then  # the bending lambdas against LAMBDA_BENDING
  bin/valve eval --data "$OUT/data" --out "$OUT/eval_unet_bending_lambdas" $(m unet bending) \
    $(for l in $BENDING_EXTRA; do echo "--model $OUT/unet_bending$l/best.safetensors=unet+bending$l"; done)
fi
echo "reports: $OUT/eval_*/report.md"
