#!/usr/bin/env bash
# Paired comparisons on the 2,500 pooled test episodes (seeds 0-4): evaluates the strongest
# BNBRL+ weights and the best baseline with per-episode outcomes (`bnbrl eval --outcomes`,
# into results/test_seeds/outcomes/<name>/), then pairs them episode by episode with
# `bnbrl compare` (SR difference with its paired 95 % interval, exact McNemar p), one row each
# in results/test_seeds/comparisons.csv. Run from the repository root after `cargo build
# --release` (13 evaluations, two at a time; ≈ 25 min on 2 cores); `--pairs-only` skips the
# evaluations and pairs the outcome files already there.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=target/release/bnbrl
out=results/test_seeds/outcomes
eval_job() { # name, model folder, extra eval arguments
  echo "$bin eval --checkpoint models/$2 ${*:3} --seeds 0-4 --threads 1 --quiet --outcomes $out/$1"
}
# The ensemble of the soup's three networks (their mean actions averaged): one eval, three folders.
ens3="--checkpoint models/bnbrl_plus_fovmix270_26m --checkpoint models/bnbrl_plus_fovmix270_27m --checkpoint models/bnbrl_plus_fovmix270_28m"
ens_job() { # name, extra eval arguments
  echo "$bin eval $ens3 ${*:2} --seeds 0-4 --threads 1 --quiet --outcomes $out/$1"
}
if [ "${1:-}" != --pairs-only ]; then {
  eval_job 26m bnbrl_plus_fovmix270_26m --fov 270 --scenario blink
  eval_job 26m bnbrl_plus_fovmix270_26m --fov 120
  eval_job 28m bnbrl_plus_fovmix270_28m --fov 270
  eval_job 28m bnbrl_plus_fovmix270_28m --fov 120
  eval_job fov120_28m bnbrl_plus_fov120_28m --fov 120
  eval_job soup bnbrl_plus_fovmix270_soup --fov 270
  eval_job soup bnbrl_plus_fovmix270_soup --fov 120
  ens_job ens3 --fov 270 --scenario blink
  ens_job ens3 --fov 120
  eval_job 27m_best bnbrl_plus_fovmix270_27m/best --fov 270
  eval_job 27m_best bnbrl_plus_fovmix270_27m/best --fov 120
  eval_job gst_hh_attn_fovcur_blink_11m gst_hh_attn_fovcur_blink_11m --fov 270 --scenario blink
  eval_job gst_hh_attn_fovcur_blink_11m gst_hh_attn_fovcur_blink_11m --fov 120
} | xargs -P 2 -I{} bash -c '{}' > /dev/null; fi
table=results/test_seeds/comparisons.csv
rm -f "$table"
pair() { "$bin" compare "$out/$1" "$out/$2" --csv "$table"; echo; }
b=bnbrl_plus
g=gst_hh_attn
# The belief-aided model against the best baseline, at 270°, in blink and at 120°.
pair 26m/${b}_standard_fov270.csv gst_hh_attn_fovcur_blink_11m/${g}_standard_fov270.csv
pair 26m/${b}_blink_fov270.csv gst_hh_attn_fovcur_blink_11m/${g}_blink_fov270.csv
pair 26m/${b}_standard_fov120.csv gst_hh_attn_fovcur_blink_11m/${g}_standard_fov120.csv
# What blink costs each (standard against blink on the same episodes).
pair 26m/${b}_standard_fov270.csv 26m/${b}_blink_fov270.csv
pair gst_hh_attn_fovcur_blink_11m/${g}_standard_fov270.csv gst_hh_attn_fovcur_blink_11m/${g}_blink_fov270.csv
# The recommended weights against their neighbours.
pair 26m/${b}_standard_fov270.csv 27m_best/${b}_standard_fov270.csv
pair 26m/${b}_standard_fov120.csv 27m_best/${b}_standard_fov120.csv
pair 26m/${b}_standard_fov270.csv 28m/${b}_standard_fov270.csv
pair 26m/${b}_standard_fov120.csv 28m/${b}_standard_fov120.csv
# The 120° fine-tune against the model it started from, at 120°.
pair 26m/${b}_standard_fov120.csv fov120_28m/${b}_standard_fov120.csv
# The parameter average of the 26.6M, 27.5M and 28.6M weights against the 26.6M model.
pair 26m/${b}_standard_fov270.csv soup/${b}_standard_fov270.csv
pair 26m/${b}_standard_fov120.csv soup/${b}_standard_fov120.csv
# The same three networks as an ensemble (mean actions averaged) against the 26.6M model.
pair 26m/${b}_standard_fov270.csv "ens3/${b}[ens:3]_standard_fov270.csv"
pair 26m/${b}_blink_fov270.csv "ens3/${b}[ens:3]_blink_fov270.csv"
pair 26m/${b}_standard_fov120.csv "ens3/${b}[ens:3]_standard_fov120.csv"
pair "ens3/${b}[ens:3]_standard_fov270.csv" "ens3/${b}[ens:3]_blink_fov270.csv"
# The one-schedule run's final weights (recommended since 2026-12-21; evaluated with outcomes by
# results/fovmix270_direct/run.sh, stage 26m, on these 2,500 episodes) against the best
# baseline, what blink costs them, and against the 26.6M model.
d=../../fovmix270_direct/outcomes/direct_26m
pair $d/${b}_standard_fov270.csv gst_hh_attn_fovcur_blink_11m/${g}_standard_fov270.csv
pair $d/${b}_blink_fov270.csv gst_hh_attn_fovcur_blink_11m/${g}_blink_fov270.csv
pair $d/${b}_standard_fov120.csv gst_hh_attn_fovcur_blink_11m/${g}_standard_fov120.csv
pair $d/${b}_standard_fov270.csv $d/${b}_blink_fov270.csv
pair $d/${b}_standard_fov270.csv 26m/${b}_standard_fov270.csv
pair $d/${b}_blink_fov270.csv 26m/${b}_blink_fov270.csv
pair $d/${b}_standard_fov120.csv 26m/${b}_standard_fov120.csv
