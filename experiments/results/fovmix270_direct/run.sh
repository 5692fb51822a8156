#!/usr/bin/env bash
# The one-schedule recipe (configs/bnbrl_plus_fovmix270_direct.toml, trained as
# models/bnbrl_plus_fovmix270_direct) against the thirteen-stage lineage at equal steps:
# its checkpoint weights at 7,008,000, 9,004,800, 11,001,600, 12,998,400, 15,004,800,
# 17,136,000, 19,996,800, 22,396,800 and 24,796,800 steps (snap_7m/ … snap_24m/) and its
# final weights at 26,600,160 steps (stage 26m: the run folder itself) against
# seed 425's and seed 426's 7M … 26.6M models
# (results/seed426/outcomes/, the same 2,500 pooled test episodes,
# seeds 0-4, mean action and weights), paired with `bnbrl compare` into
# results/fovmix270_direct/comparisons.csv. Run from the repository root after
# `cargo build --release` (≈ 3.5 min per stage on 2 cores). STAGES picks the snapshots
# (default: all of them); COMPARE_ONLY=1 skips the evaluations and rebuilds comparisons.csv
# from the outcomes already under outcomes/ (for stages evaluated one at a time while the
# run trained). SWEEP_STAGES (default: those of 20m 24m 26m that STAGES holds; empty skips it)
# also evaluates those snapshots at 150-240°.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/seed426/common.sh
O=results/fovmix270_direct
TABLE=comparisons.csv
export THREADS=${THREADS:-2}
D=models/bnbrl_plus_fovmix270_direct
STAGES=${STAGES:-7m 9m 11m 13m 15m 17m 20m 22m 24m 26m}
# The weights of a stage: a snapshot folder, or for 26m the finished run's own model.bpk.
weights() { if [ "$1" = 26m ]; then echo $D; else echo $D/snap_$1; fi; }
if [ "${COMPARE_ONLY:-0}" != 1 ]; then
  for m in $STAGES; do both direct_$m "$(weights $m)"; done
  # SWEEP_STAGES: snapshots also evaluated at the sweep's other FoVs (150-240°), into
  # $O/direct_<stage>_sweep.csv (not paired: the lineage has no outcomes there).
  swept=""
  for m in $STAGES; do case $m in 20m | 24m | 26m) swept+=" $m" ;; esac; done
  for m in ${SWEEP_STAGES-$swept}; do
    rm -f $O/direct_${m}_sweep.csv
    for f in 150 180 210 240; do ev direct_${m}_sweep --checkpoint "$(weights $m)" --fov $f; done
  done
fi
# The 13-stage lineage's outcomes are results/seed426's (same binary code, same episodes).
C=results/seed426/outcomes
rm -f $O/$TABLE
for m in $STAGES; do
  for row in standard_fov270 blink_fov270 standard_fov120; do
    for s in 425 426; do
      "$B" compare $O/outcomes/direct_$m/${b}_$row.csv $C/seed${s}_$m/${b}_$row.csv --csv $O/$TABLE; echo
    done
  done
  pair direct_$m/${b}_standard_fov270.csv direct_$m/${b}_blink_fov270.csv
done
