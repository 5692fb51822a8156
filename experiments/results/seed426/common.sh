# Sourced (from the repository root) by run.sh and run_later.sh here and by
# results/wide_pilot/run.sh and results/fovmix270_direct/run.sh, which set O to their own
# folder: the binary, the output folder and the steps the scripts repeat.
B=target/release/bnbrl
O=results/seed426
b=bnbrl_plus
# ev NAME EVAL-ARGS…: pooled evaluation (test seeds 0-4) with per-episode outcomes into
# $O/outcomes/NAME/, its rows appended to $O/NAME.csv once that exists. THREADS (default 1)
# sets --threads; the outcomes do not depend on it.
ev() {
  local name=$1; shift
  local append=(); [ -f "$O/$name.csv" ] && append=(--append)
  "$B" eval "$@" --seeds 0-4 --threads "${THREADS:-1}" --quiet --outcomes "$O/outcomes/$name" --csv "$O/$name.csv" "${append[@]}"
}
# both NAME CHECKPOINT: `ev` at 270° standard and blink, then at 120°, into a fresh $O/NAME.csv.
both() {
  rm -f "$O/$1.csv"
  ev "$1" --checkpoint "$2" --fov 270 --scenario blink
  ev "$1" --checkpoint "$2" --fov 120
}
# pair A B: `bnbrl compare` of two outcome files under $O/outcomes/, one row appended to
# $O/$TABLE (each script sets TABLE to its comparisons file).
pair() { "$B" compare "$O/outcomes/$1" "$O/outcomes/$2" --csv "$O/$TABLE"; echo; }
