#!/usr/bin/env bash
# Evaluates the strongest BNBRL+ weights (or the model suffixes given, e.g. `run.sh 28m`) on
# test seeds 1-4 (500 episodes each, streams disjoint from seed 0's fixed test episodes, from
# training and from validation) at 270° (standard and blink) and 120°, writing
# results/test_seeds/<model>.csv; pool.py then pools them with the seed-0 rows of
# results/fovmix270_*/. Run from the repository root after `cargo build --release`
# (≈ 25-75 s per 500-episode evaluation on 2 cores; 12 per model).
set -euo pipefail
bin=target/release/bnbrl
models=("$@")
[ ${#models[@]} -gt 0 ] || models=(26m 27m 27m/best 28m)
for m in "${models[@]}"; do
  name=${m//\//_}
  # A rerun rewrites the file (the evaluations are deterministic) instead of appending twice.
  rm -f "results/test_seeds/$name.csv"
  for seed in 1 2 3 4; do
    "$bin" eval --checkpoint "models/bnbrl_plus_fovmix270_$m" --scenario blink --fov 270 \
      --seed "$seed" --episodes 500 --csv "results/test_seeds/$name.csv" --append
    "$bin" eval --checkpoint "models/bnbrl_plus_fovmix270_$m" --fov 120 \
      --seed "$seed" --episodes 500 --csv "results/test_seeds/$name.csv" --append
  done
done
