#!/usr/bin/env bash
# The paper's claims as paired tests on the same test episodes: one policy (BNBRL+ by default)
# against every other policy at every FoV and in blink, from the per-episode outcomes of a
# sweep run with --outcomes (e.g. `scripts/fov_sweep.sh --blink --seeds 0-4 --outcomes --out
# results/pooled/fov_sweep.csv`).
#
#   scripts/claims.sh [options]
#     --sweep CSV         the sweep whose outcomes are paired (default results/pooled/fov_sweep.csv:
#                         its outcomes under results/pooled/fov_sweep.outcomes/)
#     --reference KIND    the policy compared with the others (default bnbrl_plus)
#     --policies "..."    the others (default: orca dsrnn gst_hh_attn bndnn bnbrl)
#     --fovs "..."        default: 270 240 210 180 150 120
#
# Writes beside the sweep:
#   paired.csv       `bnbrl compare` rows: the reference minus each policy, per FoV and in blink
#                    (SR difference, paired 95 % interval, McNemar p)
#   blink_drops.csv  `bnbrl compare --against` rows: (reference blink − reference standard) −
#                    (policy blink − policy standard), paired interval, exact sign test
# A pair whose outcome files are missing is skipped and named (run its sweep job first).
set -euo pipefail
cd "$(dirname "$0")/.."

sweep=results/pooled/fov_sweep.csv
reference=bnbrl_plus
policies="orca dsrnn gst_hh_attn bndnn bnbrl"
fovs="270 240 210 180 150 120"
while [ $# -gt 0 ]; do
  case "$1" in
    --sweep) sweep="$2"; shift 2 ;;
    --reference) reference="$2"; shift 2 ;;
    --policies) policies="$2"; shift 2 ;;
    --fovs) fovs="$2"; shift 2 ;;
    -h|--help) sed -n '2,/^set -e/{/^#/p}' "$0" | cut -c3-; exit 0 ;;
    *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

bin=target/release/bnbrl
outcomes="${sweep%.csv}.outcomes"
[ -d "$outcomes" ] || { echo "$outcomes does not exist: run the sweep with --outcomes first" >&2; exit 1; }
paired="$(dirname "$sweep")/paired.csv"
drops="$(dirname "$sweep")/blink_drops.csv"
cargo build --release --quiet
rm -f "$paired" "$drops"

skipped=0
# Runs `bnbrl compare` on the given files when they all exist.
compare() {
  local csv="$1"; shift
  local f
  for f in "$@"; do
    case "$f" in --against) continue ;; esac
    if [ ! -f "$f" ]; then echo "skipped (missing $f)" >&2; skipped=$((skipped + 1)); return; fi
  done
  "$bin" compare "$@" --csv "$csv" > /dev/null
}

for policy in $policies; do
  for fov in $fovs; do
    compare "$paired" "$outcomes/${reference}_standard_fov$fov.csv" "$outcomes/${policy}_standard_fov$fov.csv"
  done
  b="$outcomes/blink"
  compare "$paired" "$b/${reference}_blink_fov270.csv" "$b/${policy}_blink_fov270.csv"
  compare "$drops" "$b/${reference}_blink_fov270.csv" "$b/${policy}_blink_fov270.csv" \
    --against "$b/${reference}_standard_fov270.csv" "$b/${policy}_standard_fov270.csv"
done
echo "wrote $paired and $drops ($skipped pair(s) skipped)"
