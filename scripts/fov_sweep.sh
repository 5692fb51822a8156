#!/usr/bin/env bash
# FoV sweep (the seed's Fig. 2): evaluates every policy at FoV 270, 240, 210, 180, 150, 120 on
# the 500 test episodes and writes one row per policy × FoV to results/fov_sweep.csv.
#
#   scripts/fov_sweep.sh [--episodes N] [--out results/fov_sweep.csv] [--policies "orca ..."]
#
# Each (policy, FoV) evaluation is an independent `bnbrl eval` call appending one row, so the
# sweep can be split across machines (see README, "FoV sweep").
# Policies available so far: orca (the learned ones join as their issues land).
set -euo pipefail
cd "$(dirname "$0")/.."

episodes=500
out=results/fov_sweep.csv
policies="orca"
fovs="270 240 210 180 150 120"
while [ $# -gt 0 ]; do
  case "$1" in
    --episodes) episodes="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --policies) policies="$2"; shift 2 ;;
    --fovs) fovs="$2"; shift 2 ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

cargo build --release --quiet
bin=target/release/bnbrl
mkdir -p "$(dirname "$out")"
rm -f "$out"
for policy in $policies; do
  for fov in $fovs; do
    "$bin" eval --policy "$policy" --fov "$fov" --episodes "$episodes" --quiet --csv "$out" --append
  done
done
echo "wrote $out"
