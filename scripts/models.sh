# Sourced by scripts/fov_sweep.sh, scripts/robustness.sh and scripts/trajectories.sh: which
# model folder evaluates a policy, and which of its evaluations run behind the shield. ORCA has
# no model folder; a learned policy uses its shipped models/KIND, or models/KIND$SUFFIX when a
# --model-suffix is given.
learned() { [ "$1" != orca ]; }
# model_args POLICY SUFFIX: the `bnbrl eval` arguments naming that policy's model.
model_args() {
  if learned "$1" && [ -n "$2" ]; then
    echo "--checkpoint models/$1$2"
  else
    echo "--policy $1"
  fi
}
# check_model_suffix SUFFIX POLICY...: with a non-empty SUFFIX, exits 2 naming the first learned
# policy that has no models/KIND$SUFFIX folder.
check_model_suffix() {
  local suffix=$1 policy
  shift
  [ -n "$suffix" ] || return 0
  for policy in "$@"; do
    if learned "$policy" && [ ! -d "models/$policy$suffix" ]; then
      echo "--model-suffix $suffix: no models/$policy$suffix" >&2
      exit 2
    fi
  done
}
# set_variants POLICY: sets `variants` to that policy's evaluations: without the shield, and,
# when the caller's `shield` is 1 and its `shield_policies` is empty or names POLICY, also
# behind it; each is the suffix of the part files, and variant_flag the flag `bnbrl eval` gets.
set_variants() {
  variants=("")
  if [ "$shield" = 1 ]; then
    if [ -z "$shield_policies" ] || [[ " $shield_policies " == *" $1 "* ]]; then variants+=("_shield"); fi
  fi
}
variant_flag() { [ "$1" = "_shield" ] && echo " --shield" || true; }
