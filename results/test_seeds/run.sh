#!/usr/bin/env bash
# Evaluates the strongest BNBRL+ weights (or the models given: a stage suffix such as 28m, or a
# folder under models/ such as gst_hh_attn_fovcur_blink_11m) on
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
  # A BNBRL+ stage suffix (26m, 27m/best, ...) or any folder under models/.
  dir=models/bnbrl_plus_fovmix270_$m
  [ -d "$dir" ] || dir=models/$m
  # A rerun rewrites the file (the evaluations are deterministic) instead of appending twice.
  rm -f "results/test_seeds/$name.csv"
  for seed in 1 2 3 4; do
    "$bin" eval --checkpoint "$dir" --scenario blink --fov 270 \
      --seed "$seed" --episodes 500 --csv "results/test_seeds/$name.csv" --append
    "$bin" eval --checkpoint "$dir" --fov 120 \
      --seed "$seed" --episodes 500 --csv "results/test_seeds/$name.csv" --append
  done
done
