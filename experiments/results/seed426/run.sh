#!/usr/bin/env bash
# A second training seed of the BNBRL+ FoV-curriculum recipe against the first, at equal
# budgets, on the 2,500 pooled test episodes (seeds 0-4) with per-episode outcomes, then
# paired with `bnbrl compare` into results/seed426/comparisons.csv. Run from the repository
# root after `cargo build --release` (≈ 20 min on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/seed426/common.sh
TABLE=comparisons.csv
S=models/bnbrl_plus_seed426_fovcur_blink
rm -f $O/seed42[56]_*m.csv $O/ens_seeds_5.6m.csv $O/comparisons.csv
"$B" eval --checkpoint $S/stage1_360 --fov 270 --threads 1 --quiet --csv $O/seed426_2.5m_seed0.csv
ev seed426_3.7m --checkpoint $S/stage2_270 --fov 270
ev seed425_3.7m --checkpoint models/bnbrl_plus_fovcur --fov 270
ev seed426_5.6m --checkpoint $S --fov 270 --scenario blink
ev seed426_5.6m --checkpoint $S --fov 120
ev seed425_5.6m --checkpoint models/bnbrl_plus_fovcur_blink --fov 270 --scenario blink
ev seed425_5.6m --checkpoint models/bnbrl_plus_fovcur_blink --fov 120
ev ens_seeds_5.6m --checkpoint $S --checkpoint models/bnbrl_plus_fovcur_blink --fov 270
pair seed426_3.7m/${b}_standard_fov270.csv seed425_3.7m/${b}_standard_fov270.csv
pair seed426_5.6m/${b}_standard_fov270.csv seed425_5.6m/${b}_standard_fov270.csv
pair seed426_5.6m/${b}_blink_fov270.csv seed425_5.6m/${b}_blink_fov270.csv
pair seed426_5.6m/${b}_standard_fov120.csv seed425_5.6m/${b}_standard_fov120.csv
pair "ens_seeds_5.6m/${b}[ens:2]_standard_fov270.csv" seed425_5.6m/${b}_standard_fov270.csv
pair "ens_seeds_5.6m/${b}[ens:2]_standard_fov270.csv" seed426_5.6m/${b}_standard_fov270.csv
pair seed426_5.6m/${b}_standard_fov270.csv seed426_5.6m/${b}_blink_fov270.csv
pair seed425_5.6m/${b}_standard_fov270.csv seed425_5.6m/${b}_blink_fov270.csv
