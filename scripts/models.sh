# Sourced by scripts/fov_sweep.sh and scripts/trajectories.sh: which model folder evaluates a
# policy. ORCA has none; a learned policy uses its shipped models/KIND, or models/KIND$SUFFIX
# when a --model-suffix is given.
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
