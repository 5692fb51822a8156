#!/usr/bin/env bash
# Rebuilds models/gst_hh_attn (GST+HH Attn, 11,000,160 steps) into runs/gst_hh_attn_11m: the
# six invocations it was trained by. Its second invocation stopped part-way through a
# learning-rate schedule (annealed toward 7M steps, stopped at update 5,700, then re-aimed at
# 6M), which a recipe's stages cannot express, so it stays a script. ≈ 4.5 h on 2 cores.
# The shared recipe (configs/gst_hh_attn.toml) trains this kind like the other four.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release --quiet
bnbrl=target/release/bnbrl
out=runs/gst_hh_attn_11m
fov360=experiments/configs/gst_hh_attn_fov360.toml
blink=experiments/configs/gst_hh_attn_fovcur_blink.toml
$bnbrl train --config $fov360 --out $out                                        # 2.5M at 360°, update 5,209
$bnbrl train --config $fov360 --out $out --resume --steps 7000000 --max-updates 491  # to update 5,700
$bnbrl train --config $fov360 --out $out --resume --steps 6000000               # to 6.0M, update 12,500
$bnbrl train --config $blink --out $out --resume                                # 270°, 8 blink envs, to 7.0M
$bnbrl train --config $blink --out $out --resume --steps 9000000
$bnbrl train --config $blink --out $out --resume --steps 11000000               # update 22,917
