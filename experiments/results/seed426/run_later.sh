#!/usr/bin/env bash
# The second training seed continued along seed 425's later stages (5.6M -> 7M -> 9M -> 11M
# steps: models/bnbrl_plus_seed426_fovcur_blink_11m, its 7M and 9M weights in stage4_7m/ and
# stage5_9m/; then -> 13M -> 15M: models/bnbrl_plus_seed426_fovcur_blink_15m, its 13M weights
# in stage6_13m/; then -> 17.1M: models/bnbrl_plus_seed426_fovcur_blink_17m; then along the
# FoV-mix stages -> 20M: models/bnbrl_plus_seed426_fovmix270_20m, -> 22.4M:
# models/bnbrl_plus_seed426_fovmix270_22m, -> 24.8M: models/bnbrl_plus_seed426_fovmix270_24m,
# then with 10 blink environments -> 26.6M: models/bnbrl_plus_seed426_fovmix270_26m)
# against seed 425's 7M … 26.6M models (the last four are models/bnbrl_plus_fovmix270_20m,
# _22m, _24m and _26m, the shipped one), on the 2,500 pooled test episodes
# (seeds 0-4) with per-episode outcomes, paired with `bnbrl compare` into
# results/seed426/comparisons_later.csv. Run from the repository root after
# `cargo build --release` (≈ 55 min on 2 cores with THREADS=2, which runs each evaluation on
# 2 threads with the same outcomes). Parts may run alone: `run_later.sh seed425`,
# `run_later.sh seed426`, `run_later.sh compare`; no argument runs all three. STAGES picks the
# budgets (default all ten); `compare` rewrites the table for the budgets STAGES names.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/seed426/common.sh
TABLE=comparisons_later.csv
S11=models/bnbrl_plus_seed426_fovcur_blink_11m
S15=models/bnbrl_plus_seed426_fovcur_blink_15m
S17=models/bnbrl_plus_seed426_fovcur_blink_17m
STAGES=${STAGES:-7m 9m 11m 13m 15m 17m 20m 22m 24m 26m}
part=${1:-all}
if [ "$part" = all ] || [ "$part" = seed425 ]; then
  declare -A at425=([20m]=models/bnbrl_plus_fovmix270_20m [22m]=models/bnbrl_plus_fovmix270_22m
    [24m]=models/bnbrl_plus_fovmix270_24m [26m]=models/bnbrl_plus_fovmix270_26m)
  for m in $STAGES; do both seed425_$m "${at425[$m]:-models/bnbrl_plus_fovcur_blink_$m}"; done
fi
if [ "$part" = all ] || [ "$part" = seed426 ]; then
  declare -A at=([7m]=$S11/stage4_7m [9m]=$S11/stage5_9m [11m]=$S11 [13m]=$S15/stage6_13m [15m]=$S15
    [17m]=$S17 [20m]=models/bnbrl_plus_seed426_fovmix270_20m
    [22m]=models/bnbrl_plus_seed426_fovmix270_22m [24m]=models/bnbrl_plus_seed426_fovmix270_24m
    [26m]=models/bnbrl_plus_seed426_fovmix270_26m)
  for m in $STAGES; do both seed426_$m "${at[$m]}"; done
fi
if [ "$part" = all ] || [ "$part" = compare ]; then
  rm -f "$O/$TABLE"
  for m in $STAGES; do
    for row in standard_fov270 blink_fov270 standard_fov120; do
      pair seed426_$m/${b}_$row.csv seed425_$m/${b}_$row.csv
    done
    for s in 425 426; do
      pair seed${s}_$m/${b}_standard_fov270.csv seed${s}_$m/${b}_blink_fov270.csv
    done
  done
fi
