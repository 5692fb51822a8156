#!/usr/bin/env bash
# Robustness table (beyond the paper): every policy, unchanged, in each stress scenario at 270°
# (docs/design.md §8b), beside its standard row, with the paired SR difference to standard.
#
#   scripts/robustness.sh [options]
#     --episodes N        test episodes per evaluation (default 500)
#     --seeds FIRST-LAST  pool test seeds (e.g. 0-4 for 2,500 episodes; default: seed 0 only)
#     --policies "..."    default: orca gst_hh_attn bnbrl_plus
#     --shield            also every policy behind the safety shield (rows KIND+shield)
#     --shield-policies "..."  only these policies also behind the shield (e.g. bnbrl_plus:
#                         the table's four rows ORCA, GST+HH Attn, BNBRL+, BNBRL+ with shield)
#     --levels all        besides the default levels (crowd30, fast2x, reactive, noisy0.1m20pct,
#                         occlusion) also crowd5, crowd10, fast1.5x and noisy0.05m5pct
#     --jobs N            evaluations run in parallel (default: number of cores)
#     --out CSV           default results/robustness.csv; the paired differences go to
#                         <out>_paired.csv, the outcome files under <out>.outcomes/, the
#                         figure to figures/robustness.svg beside it
#     --list              print one command per independent job and exit; run them anywhere,
#                         then `--merge`
#     --merge             only merge the per-job CSVs of a previous run and pair the outcomes
#
# A policy's default levels are one job (`bnbrl eval --scenario crowd,fast,reactive,noisy,occlusion`,
# one standard run shared by the five); each extra level is a job of its own.
set -euo pipefail
cd "$(dirname "$0")/.."

episodes=500
seeds=""
policies="orca gst_hh_attn bnbrl_plus"
shield=0
shield_policies=""
levels=default
jobs=$(nproc 2>/dev/null || echo 2)
out=results/robustness.csv
mode=run
while [ $# -gt 0 ]; do
  case "$1" in
    --episodes) episodes="$2"; shift 2 ;;
    --seeds)
      [[ "$2" =~ ^[0-9]+(-[0-9]+)?$ ]] || { echo "--seeds $2: expected FIRST-LAST, e.g. 0-4" >&2; exit 2; }
      seeds="$2"; shift 2 ;;
    --policies) policies="$2"; shift 2 ;;
    --shield) shield=1; shift ;;
    --shield-policies) shield=1; shield_policies="$2"; shift 2 ;;
    --levels)
      [[ "$2" = default || "$2" = all ]] || { echo "--levels $2: expected default or all" >&2; exit 2; }
      levels="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --list) mode=list; shift ;;
    --merge) mode=merge; shift ;;
    -h|--help) sed -n '2,/^set -e/{/^#/p}' "$0" | cut -c3-; exit 0 ;;
    *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

bin=target/release/bnbrl
parts="${out%.csv}.parts"
outcomes="${out%.csv}.outcomes"
paired="${out%.csv}_paired.csv"
threads=$(( jobs > 1 ? 1 : 0 ))
test_set="--episodes $episodes"
[ -n "$seeds" ] && test_set="$test_set --seeds $seeds"
default_scenarios="crowd,fast,reactive,noisy,occlusion"
# Extra levels: "name|--scenario S --set KEY=VALUE …".
extra_levels=(
  "crowd5|--scenario crowd --set crowd.human_count=5"
  "crowd10|--scenario crowd --set crowd.human_count=10"
  "fast1.5x|--scenario fast --set fast.speed_scale=1.5"
  "noisy0.05m5pct|--scenario noisy --set noisy.position_sigma_m=0.05 --set noisy.miss_probability=0.05"
)

source scripts/models.sh

# `names` of the jobs of one policy variant, in table order.
job_names() {
  echo main
  if [ "$levels" = all ]; then
    for level in "${extra_levels[@]}"; do echo "${level%%|*}"; done
  fi
}

job_commands() {
  for policy in $policies; do
    set_variants "$policy"
    for variant in "${variants[@]}"; do
      local flag base
      flag="$(variant_flag "$variant")"
      base="$bin eval --policy $policy --fov 270 $test_set$flag --threads $threads --quiet"
      echo "$base --scenario $default_scenarios --outcomes $outcomes/${policy}${variant} --csv $parts/${policy}${variant}_main.csv"
      if [ "$levels" = all ]; then
        for level in "${extra_levels[@]}"; do
          local name="${level%%|*}" args="${level#*|}"
          echo "$base $args --outcomes $outcomes/${policy}${variant}_$name --csv $parts/${policy}${variant}_$name.csv"
        done
      fi
    done
  done
}

merge() {
  mkdir -p "$(dirname "$out")"
  local first=1 expected="" header
  : > "$out"
  rm -f "$paired"
  for policy in $policies; do
    set_variants "$policy"
    for variant in "${variants[@]}"; do
      for name in $(job_names); do
        local part="$parts/${policy}${variant}_$name.csv"
        [ -f "$part" ] || { echo "missing $part (run its job first)" >&2; exit 1; }
        header="$(head -n 1 "$part")"
        [ -z "$expected" ] && expected="$header"
        [ "$header" = "$expected" ] || { echo "$part has another CSV header (another bnbrl version?); re-run its job" >&2; exit 1; }
        if [ $first = 1 ]; then head -n 1 "$part" >> "$out"; first=0; fi
        # The main job's standard row is the policy's reference; the extra levels repeat it.
        if [ "$name" = main ]; then tail -n +2 "$part" >> "$out"; else tail -n +2 "$part" | grep -v ',standard,' >> "$out"; fi
        # Each stress run paired with the standard run of the same job: the SR difference
        # stress − standard with its paired interval and McNemar's p.
        local dir="$outcomes/${policy}${variant}"
        [ "$name" = main ] || dir="${dir}_$name"
        local label="${policy}"
        [ "$variant" = _shield ] && label="${policy}+shield"
        for file in "$dir/${label}"_*_fov270.csv; do
          case "$file" in *_standard_fov270.csv) continue ;; esac
          "$bin" compare "$file" "$dir/${label}_standard_fov270.csv" --csv "$paired" > /dev/null
        done
      done
    done
  done
  "$bin" plot --robustness "$out" --out "$(dirname "$out")/figures"
  echo "wrote $out and $paired"
}

case "$mode" in
  list) job_commands; exit 0 ;;
  merge) merge; exit 0 ;;
esac

cargo build --release --quiet
mkdir -p "$parts"
job_commands | xargs -P "$jobs" -I{} bash -c '{}'
merge
