#!/bin/bash
# Evaluate candidate weights on test seeds 5-8 (2,000 episodes per setting; disjoint from the
# reported seeds 0-4, from training and from validation): 270° standard and blink, and 120°.
# Usage: THREADS=2 select.sh NAME=DIR [NAME=DIR ...]   (run from the repository root)
# Writes parts/NAME_fov270.csv (standard and blink rows) and parts/NAME_fov120.csv, the
# per-episode outcomes into outcomes/NAME/, and appends each run's time to timings.txt;
# score.py then builds selection.csv from parts/.
set -euo pipefail
B=${BNBRL:-target/release/bnbrl}
T=${THREADS:-2}
R=results/checkpoint_selection
mkdir -p $R/outcomes
for arg in "$@"; do
  name=${arg%%=*}; dir=${arg#*=}
  for fov in 270 120; do
    scen=standard; [ $fov = 270 ] && scen=blink
    csv=$R/parts/${name}_fov$fov.csv; mkdir -p $R/parts
    s=$(date +%s.%N)
    $B eval --checkpoint "$dir" --scenario $scen --fov $fov --seeds 5-8 --threads $T --quiet \
      --csv "$csv" --outcomes $R/outcomes/$name > /dev/null
    echo "$name fov$fov $(echo "$(date +%s.%N) - $s" | bc) s" >> $R/timings.txt
  done
done
