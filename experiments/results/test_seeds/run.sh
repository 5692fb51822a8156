#!/usr/bin/env bash
# Evaluates the strongest BNBRL+ weights and the best baseline on 2,500 test episodes: 500 of
# each of test seeds 0-4 pooled (`bnbrl eval --seeds 0-4`; seed 0 is the protocol's fixed test
# set, seeds 1-4 four more draws from the same distribution, disjoint from each other, from
# training and from validation). Writes results/test_seeds/<name>/fov_sweep.csv and blink.csv
# (eval CSV rows: pooled SR and interval, each seed's SR in seed_sr_pct) through
# scripts/fov_sweep.sh. Run from the repository root:
#
#   results/test_seeds/run.sh [NAME...]   # default: every model below, in this order
#
# direct_26m (the one-schedule run's final weights, recommended), 26m, gst_hh_attn_fovcur_blink_11m
# and orca at every FoV of the sweep, the other weights at 270° and 120° only (the figures the
# targets are judged on); blink at 270° for all. Then draws the direct_26m, GST+HH Attn and ORCA
# rows into results/test_seeds/figures/ (fov_sweep.svg, blink.svg).
set -euo pipefail
cd "$(dirname "$0")/../.."
# name -> policy, model folder suffix (models/<policy><suffix>; - for ORCA, which has none), FoVs
spec() {
  case "$1" in
    orca) echo "orca - 270 240 210 180 150 120" ;;
    direct_26m) echo "bnbrl_plus _fovmix270_direct 270 240 210 180 150 120" ;;
    26m) echo "bnbrl_plus _fovmix270_26m 270 240 210 180 150 120" ;;
    gst_hh_attn_fovcur_blink_11m) echo "gst_hh_attn _fovcur_blink_11m 270 240 210 180 150 120" ;;
    27m) echo "bnbrl_plus _fovmix270_27m 270 120" ;;
    27m_best) echo "bnbrl_plus _fovmix270_27m/best 270 120" ;;
    28m) echo "bnbrl_plus _fovmix270_28m 270 120" ;;
    fov120_28m) echo "bnbrl_plus _fov120_28m 270 120" ;;
    soup) echo "bnbrl_plus _fovmix270_soup 270 120" ;;
    *) echo "unknown model $1; known: direct_26m 26m gst_hh_attn_fovcur_blink_11m orca 27m 27m_best 28m fov120_28m soup" >&2; exit 2 ;;
  esac
}
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(direct_26m 26m gst_hh_attn_fovcur_blink_11m orca 27m 27m_best 28m fov120_28m soup)
for name in "${names[@]}"; do spec "$name" > /dev/null; done
for name in "${names[@]}"; do
  read -r policy suffix fovs <<< "$(spec "$name")"
  model=()
  [ "$suffix" = - ] || model=(--model-suffix "$suffix")
  scripts/fov_sweep.sh --policies "$policy" "${model[@]}" --fovs "$fovs" \
    --seeds 0-4 --blink --out "results/test_seeds/$name/fov_sweep.csv"
done
# The figure of the models pooled at every FoV: SR with its interval against FoV, beside the paper's.
figure=(direct_26m gst_hh_attn_fovcur_blink_11m orca)
plot=()
for name in "${figure[@]}"; do
  [ -f "results/test_seeds/$name/blink.csv" ] || continue
  plot+=(--sweep "results/test_seeds/$name/fov_sweep.csv" --blink "results/test_seeds/$name/blink.csv")
done
[ ${#plot[@]} -eq 0 ] || target/release/bnbrl plot "${plot[@]}" --out results/test_seeds/figures
