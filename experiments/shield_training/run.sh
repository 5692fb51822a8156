#!/usr/bin/env bash
# Issue 43, item 4: does training with the shield in the loop help? The shipped BNBRL+
# (models/bnbrl_plus, 26,600,160 steps) is trained on for STEPS more environment steps at a
# constant learning rate twice, from its checkpoint: once with the shield in the loop
# (runs/ft_shield) and once without (runs/ft_control, so that more training alone is not
# mistaken for the shield's effect). Both, and the shipped model, are then evaluated with the
# shield on validation episodes (never the test seeds).
# Usage: experiments/shield_training/run.sh [train|eval]
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${BIN:-target/release/bnbrl}
STEPS=${STEPS:-384000}          # 800 updates of 16 x 30 steps
LR=${LR:-2e-5}                  # stage 3 ended annealed to 0 from 1e-4
total=$((26600160 + STEPS))
case "${1:-train}" in
train)
  for run in ft_shield ft_control; do
    shield=false; [ "$run" = ft_shield ] && shield=true
    if [ ! -d "runs/$run" ]; then
      mkdir -p runs && cp -r models/bnbrl_plus "runs/$run"
    fi
    "$BIN" train --config models/bnbrl_plus/config.toml --out "runs/$run" --resume \
      --steps "$total" --set "train.lr=$LR" --set train.lr_anneal=false \
      --set train.keep_best=false --set "shield.enabled=$shield" --quiet \
      >> "runs/$run.log" 2>&1 &
  done
  wait
  ;;
eval)
  out=experiments/results/shield_training
  mkdir -p "$out"
  # The shipped model too, with per-episode outcomes, so that each pair is compared
  # episode by episode: `bnbrl compare $out/outcomes/A/F $out/outcomes/B/F`.
  for run in ft_shield ft_control shipped; do
    model=(--checkpoint "runs/$run")
    [ "$run" = shipped ] && model=(--policy bnbrl_plus)
    # The blink evaluation writes the standard 270° row beside the blink row.
    for s in "--scenario blink" "--fov 120"; do
      name=$(echo "$s" | tr -d ' -' | sed 's/scenario//')
      csv="$out/${run}_${name}.csv"
      [ -f "$csv" ] && continue
      # --shield also for the control: each model is compared as it would be deployed.
      nice -n 19 "$BIN" eval "${model[@]}" --split validation $s --shield \
        --outcomes "$out/outcomes/$run" --threads 2 --quiet --csv "$csv"
    done
  done
  ;;
*) echo "usage: $0 [train|eval]" >&2; exit 2 ;;
esac
