#!/usr/bin/env bash
# Doubled widths against the compact widths at equal budget: models/bnbrl_plus_wide_fovcur
# (every width doubled, 3.7M steps of the FoV-curriculum recipe's first two stages) against
# the two compact seeds at the same budget (models/bnbrl_plus_fovcur, seed 425, and
# models/bnbrl_plus_seed426_fovcur_blink/stage2_270, seed 426), on the 2,500 pooled test
# episodes (seeds 0-4, mean action and weights), paired with `bnbrl compare` into
# results/wide_pilot/comparisons.csv. The compact 270° outcomes are results/seed426's.
# Run from the repository root after `cargo build --release` (≈ 8 min on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/seed426/common.sh
O=results/wide_pilot
TABLE=comparisons.csv
export THREADS=2
W=models/bnbrl_plus_wide_fovcur
S426=models/bnbrl_plus_seed426_fovcur_blink/stage2_270
rm -f $O/*.csv
"$B" eval --checkpoint $W/stage1_360 --fov 270 --threads "$THREADS" --quiet --csv $O/wide_2.5m_seed0.csv
ev wide_3.7m --checkpoint $W --fov 270
ev wide_3.7m --checkpoint $W --fov 120
ev seed425_3.7m --checkpoint models/bnbrl_plus_fovcur --fov 120
ev seed426_3.7m --checkpoint $S426 --fov 120
# The compact 270° outcomes are results/seed426's (same binary code, same episodes).
C=results/seed426/outcomes
"$B" compare $O/outcomes/wide_3.7m/${b}_standard_fov270.csv $C/seed425_3.7m/${b}_standard_fov270.csv --csv $O/$TABLE; echo
"$B" compare $O/outcomes/wide_3.7m/${b}_standard_fov270.csv $C/seed426_3.7m/${b}_standard_fov270.csv --csv $O/$TABLE; echo
pair wide_3.7m/${b}_standard_fov120.csv seed425_3.7m/${b}_standard_fov120.csv
pair wide_3.7m/${b}_standard_fov120.csv seed426_3.7m/${b}_standard_fov120.csv
pair seed426_3.7m/${b}_standard_fov120.csv seed425_3.7m/${b}_standard_fov120.csv
