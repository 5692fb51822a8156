#!/usr/bin/env bash
# Trajectory comparison (the seed's Fig. 3): the same test episode driven by every policy,
# two SVGs each in results/figures/: the still (robot path, humans, FoV wedge, and the
# beliefs of the belief-aided policies) and the animated episode (`bnbrl render --animate`).
#
#   scripts/trajectories.sh [--episode I] [--fov DEG] [--scenario standard|blink|…] [--policies "..."] [--at 0,20,40] [--model-suffix S]
#
# --model-suffix S drives the learned policies with models/KIND$S instead of the shipped
# models/KIND (as in scripts/fov_sweep.sh; e.g. a folder of your own), and
# names their figures trajectory_KIND$S_….svg; ORCA has no model and keeps its name.
set -euo pipefail
cd "$(dirname "$0")/.."

episode=3
fov=270
scenario=standard
policies="orca dsrnn gst_hh_attn bndnn bnbrl bnbrl_plus"
at=""
model_suffix=""
while [ $# -gt 0 ]; do
  case "$1" in
    --episode) episode="$2"; shift 2 ;;
    --fov) fov="$2"; shift 2 ;;
    --scenario) scenario="$2"; shift 2 ;;
    --policies) policies="$2"; shift 2 ;;
    --at) at="$2"; shift 2 ;;
    --model-suffix) model_suffix="$2"; shift 2 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

source scripts/models.sh
# shellcheck disable=SC2086 # the policy list splits on spaces
check_model_suffix "$model_suffix" $policies
cargo build --release --quiet
bin=target/release/bnbrl
mkdir -p results/figures
# Recordings go to results/trajectories/ (not committed: this script remakes them).
for policy in $policies; do
  label=$policy
  learned "$policy" && label=$policy$model_suffix
  tag=""
  [ "$scenario" != standard ] && tag="_$scenario"
  rec="results/trajectories/${label}${tag}_fov${fov}"
  # shellcheck disable=SC2046 # model_args is two words
  "$bin" eval $(model_args "$policy" "$model_suffix") --fov "$fov" --scenario "$scenario" --episodes $((episode + 1)) --record "$rec" --quiet > /dev/null
  name=$(printf 'episode_%04d.csv' "$episode")
  figure="results/figures/trajectory_${label}${tag}_fov${fov}_episode${episode}"
  args=("$rec/$name" --out "$figure.svg")
  [ -n "$at" ] && args+=(--at "$at")
  "$bin" render "${args[@]}"
  "$bin" render --animate "$rec/$name" --out "${figure}_animated.svg"
done
