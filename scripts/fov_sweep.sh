#!/usr/bin/env bash
# FoV sweep (the seed's Fig. 2) and blink table (Table I): evaluates every policy at FoV 270,
# 240, 210, 180, 150, 120 on the 500 test episodes and writes one row per policy × FoV to
# results/fov_sweep.csv; with --blink also every policy in the blink scenario at 270° (Δ columns
# against its standard row) to results/blink.csv. Learned policies use their shipped models in
# models/KIND (trained at 270°) unless --train-per-fov is given.
#
#   scripts/fov_sweep.sh [options]
#     --episodes N        test episodes per evaluation (default 500)
#     --seeds FIRST-LAST  pool test seeds FIRST..LAST: N episodes of each, one row per policy × FoV
#                         with the pooled SR and interval and each seed's SR (default: seed 0 only,
#                         the protocol's 500 test episodes; e.g. --seeds 0-4 for 2,500)
#     --outcomes          also write every evaluation's per-episode outcomes under <out>.outcomes/
#                         (<policy>_standard_fov<F>.csv; the blink jobs' in <out>.outcomes/blink/),
#                         to pair any two with `bnbrl compare A B`
#     --policies "..."    default: orca dsrnn gst_hh_attn bndnn bnbrl bnbrl_plus
#     --fovs "..."        default: 270 240 210 180 150 120
#     --jobs N            evaluations run in parallel (default: number of cores)
#     --blink             also write the blink table
#     --out CSV           sweep CSV (default results/fov_sweep.csv); the blink CSV goes beside it
#     --train-per-fov     first train one model per learned policy and FoV (runs/sweep/KIND_fovF:
#                         the config's base settings without its recipe stages, --steps N each,
#                         default 2500000), then evaluate those
#     --steps N           training steps per model with --train-per-fov
#     --model-suffix S    evaluate models/KIND$S instead of models/KIND (e.g. _fovcur, the
#                         FoV-curriculum models); write such a sweep to its own --out
#     --list              print one command per independent job (for GNU parallel or a cluster
#                         scheduler) and exit; run them anywhere, then `--merge`
#     --merge             only merge the per-job CSVs of a previous run into the output CSVs
#     --shield            also evaluate every policy behind the safety shield (`bnbrl eval
#                         --shield`): its rows (KIND+shield) follow each policy's own rows
#     --shield-policies "..."  only these policies also behind the shield (implies --shield;
#                         e.g. "gst_hh_attn bnbrl_plus" in a six-policy sweep)
#
# Every job writes its own CSV under <out>.parts/ (policy_fovF.csv, policy_blink.csv); the
# final CSVs are these concatenated in table order, so jobs may finish in any order.
set -euo pipefail
cd "$(dirname "$0")/.."

episodes=500
seeds=""
outcomes=0
out=results/fov_sweep.csv
policies="orca dsrnn gst_hh_attn bndnn bnbrl bnbrl_plus"
fovs="270 240 210 180 150 120"
jobs=$(nproc 2>/dev/null || echo 2)
blink=0
train_per_fov=0
steps=2500000
model_suffix=""
shield=0
shield_policies=""
mode=run
while [ $# -gt 0 ]; do
  case "$1" in
    --episodes) episodes="$2"; shift 2 ;;
    --seeds)
      [[ "$2" =~ ^[0-9]+(-[0-9]+)?$ ]] || { echo "--seeds $2: expected FIRST-LAST, e.g. 0-4" >&2; exit 2; }
      seeds="$2"; shift 2 ;;
    --outcomes) outcomes=1; shift ;;
    --out) out="$2"; shift 2 ;;
    --policies) policies="$2"; shift 2 ;;
    --fovs) fovs="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --blink) blink=1; shift ;;
    --train-per-fov) train_per_fov=1; shift ;;
    --steps) steps="$2"; shift 2 ;;
    --list) mode=list; shift ;;
    --merge) mode=merge; shift ;;
    --model-suffix) model_suffix="$2"; shift 2 ;;
    --shield) shield=1; shift ;;
    --shield-policies) shield=1; shield_policies="$2"; shift 2 ;;
    -h|--help) sed -n '2,/^set -e/{/^#/p}' "$0" | cut -c3-; exit 0 ;;
    *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

bin=target/release/bnbrl
parts="${out%.csv}.parts"
blink_out="$(dirname "$out")/blink.csv"
# One evaluation thread per job when jobs share the machine.
threads=$(( jobs > 1 ? 1 : 0 ))
# The test episodes of every evaluation: N of seed 0, or N of each pooled seed.
test_set="--episodes $episodes"
[ -n "$seeds" ] && test_set="$test_set --seeds $seeds"
# Per-episode outcomes: the blink jobs (which also run the standard scenario at 270°) write
# into their own folder, so no two jobs write the same file.
standard_outcomes=""
blink_outcomes=""
if [ "$outcomes" = 1 ]; then
  standard_outcomes=" --outcomes ${out%.csv}.outcomes"
  blink_outcomes=" --outcomes ${out%.csv}.outcomes/blink"
fi

source scripts/models.sh

# The commands of every independent job, one per line.
job_commands() {
  for policy in $policies; do
    set_variants "$policy"
    for variant in "${variants[@]}"; do
      local flag
      flag="$(variant_flag "$variant")"
      for fov in $fovs; do
        local part="$parts/${policy}${variant}_fov${fov}.csv"
        if learned "$policy" && [ "$train_per_fov" = 1 ]; then
          local run="runs/sweep/${policy}_fov${fov}"
          local train="$bin train --config configs/$policy.toml --set train.stages=[] --fov $fov --steps $steps --out $run --quiet"
          # Resumes a run that was stopped, so a rescheduled job continues where it left off.
          echo "if [ -f $run/checkpoint/state.bin ]; then $train --resume; else $train; fi && $bin eval --checkpoint $run --fov $fov $test_set$standard_outcomes$flag --threads $threads --quiet --csv $part"
        else
          echo "$bin eval $(model_args "$policy" "$model_suffix") --fov $fov $test_set$standard_outcomes$flag --threads $threads --quiet --csv $part"
        fi
      done
      if [ "$blink" = 1 ]; then
        echo "$bin eval $(model_args "$policy" "$model_suffix") --fov 270 --scenario blink $test_set$blink_outcomes$flag --threads $threads --quiet --csv $parts/${policy}${variant}_blink.csv"
      fi
    done
  done
}

# Every part must exist and carry the same CSV header (parts written by an older bnbrl have
# fewer columns; concatenating them would give a file no reader accepts).
check_part() {
  local part="$1" header
  [ -f "$part" ] || { echo "missing $part (run its job first)" >&2; exit 1; }
  header="$(head -n 1 "$part")"
  if [ -z "${expected_header:-}" ]; then expected_header="$header"; return; fi
  if [ "$header" != "$expected_header" ]; then
    echo "$part has a different CSV header from the other parts (written by another bnbrl version?); re-run its job" >&2
    exit 1
  fi
}

merge() {
  mkdir -p "$(dirname "$out")"
  expected_header=""
  for policy in $policies; do
    set_variants "$policy"
    for variant in "${variants[@]}"; do
      for fov in $fovs; do
        check_part "$parts/${policy}${variant}_fov${fov}.csv"
      done
      if [ "$blink" = 1 ]; then check_part "$parts/${policy}${variant}_blink.csv"; fi
    done
  done
  local first=1
  : > "$out"
  for policy in $policies; do
    set_variants "$policy"
    for variant in "${variants[@]}"; do
      for fov in $fovs; do
        local part="$parts/${policy}${variant}_fov${fov}.csv"
        if [ $first = 1 ]; then cat "$part" >> "$out"; first=0; else tail -n +2 "$part" >> "$out"; fi
      done
    done
  done
  echo "wrote $out"
  if [ "$blink" = 1 ]; then
    first=1
    : > "$blink_out"
    for policy in $policies; do
      set_variants "$policy"
      for variant in "${variants[@]}"; do
        local part="$parts/${policy}${variant}_blink.csv"
        # Keep the header and the blink row (the standard row is its Δ reference).
        if [ $first = 1 ]; then head -n 1 "$part" >> "$blink_out"; first=0; fi
        grep ',blink,' "$part" >> "$blink_out"
      done
    done
    echo "wrote $blink_out"
  fi
}

# shellcheck disable=SC2086 # the policy list splits on spaces
check_model_suffix "$model_suffix" $policies

case "$mode" in
  list) job_commands; exit 0 ;;
  merge) merge; exit 0 ;;
esac

cargo build --release --quiet
mkdir -p "$parts"
job_commands | xargs -P "$jobs" -I{} bash -c '{}'
merge
