#!/usr/bin/env bash
# Reproduce results/: Hopper-v5, variants teac and sac (VARIANTS="teac sac published-code"
# adds the authors' code's behaviour), seeds 0-2, 100,000 steps each,
# then the figures and the summary table. Runs JOBS trainings at a time (default 2, one
# per core; each uses one BLAS thread).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-results/hopper}
STEPS=${STEPS:-100000}
JOBS=${JOBS:-2}
VARIANTS=${VARIANTS:-teac sac}
mkdir -p "$OUT"
jobs_list=()
for variant in $VARIANTS; do
  for seed in 0 1 2; do
    jobs_list+=("$variant $seed")
  done
done
printf '%s\n' "${jobs_list[@]}" | xargs -P "$JOBS" -L 1 bash -c '
  variant=$0; seed=$1; dir='"$OUT"'/${variant}_seed${seed}
  if [ -f "$dir/checkpoint.npz" ]; then
    teac-np train --resume "$dir" --steps '"$STEPS"' --no-progress
  else
    teac-np train --env Hopper-v5 --variant "$variant" --seed "$seed" --steps '"$STEPS"' \
      --out "$dir" --no-progress
  fi || echo "run $dir stopped with an error (see above); its rows so far are kept"'
teac-np plot "$OUT"/*_seed* --out results/hopper_returns.png
python scripts/summarize_results.py "$OUT" > results/summary.md
cat results/summary.md
