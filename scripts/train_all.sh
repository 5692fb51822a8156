#!/usr/bin/env bash
# Trains every learned kind with its recipe (configs/KIND.toml), or prints one `bnbrl train`
# command per kind and seed for GNU parallel or a cluster scheduler (a Slurm array, one line a
# task). Each run writes runs/KIND (runs/KIND_seedS with --seeds) and resumes exactly where it
# stopped with --resume.
#
#   scripts/train_all.sh [options]
#     --kinds "..."   default: dsrnn gst_hh_attn bndnn bnbrl bnbrl_plus
#     --seeds "..."   training seeds (default: the config's train.seed, 425)
#     --resume        continue runs that have a checkpoint
#     --list          print the commands and exit
#
#   scripts/train_all.sh --list --seeds "425 426" | parallel -j1
set -euo pipefail
cd "$(dirname "$0")/.."

kinds="dsrnn gst_hh_attn bndnn bnbrl bnbrl_plus"
seeds=""
resume=""
list=0
while [ $# -gt 0 ]; do
  case "$1" in
    --kinds) kinds="$2"; shift 2 ;;
    --seeds) seeds="$2"; shift 2 ;;
    --resume) resume=" --resume"; shift ;;
    --list) list=1; shift ;;
    *) echo "unknown option $1 (see the header of $0)" >&2; exit 2 ;;
  esac
done
for kind in $kinds; do
  [ -f "configs/$kind.toml" ] || { echo "--kinds: no configs/$kind.toml" >&2; exit 2; }
done
for seed in $seeds; do
  [[ "$seed" =~ ^[0-9]+$ ]] || { echo "--seeds: $seed is not a whole number" >&2; exit 2; }
done

bin=target/release/bnbrl
commands() {
  for kind in $kinds; do
    if [ -z "$seeds" ]; then
      echo "$bin train --config configs/$kind.toml --out runs/$kind$resume"
    else
      for seed in $seeds; do
        echo "$bin train --config configs/$kind.toml --seed $seed --out runs/${kind}_seed$seed$resume"
      done
    fi
  done
}

if [ "$list" = 1 ]; then
  commands
  exit 0
fi
cargo build --release --quiet
commands | while read -r command; do
  echo "$command" >&2
  $command
done
