#!/usr/bin/env bash
# Runs the next leg of a scaled case: continues from the newest checkpoint of its earlier legs
# (runs/scaled/CASE-legK/checkpoints) for at most LEG steps, into runs/scaled/CASE-leg(K+1).
#   scenes/scaled/legs.sh el3-n7-trigger 5000   # the turbulence trigger (order 7, ≈ 7 min)
#   scenes/scaled/legs.sh el3-n7 30000          # order 7: frozen bed from the trigger's flow,
#                                               # release at step 20000, statistics (≈ 1 h)
#   FROM=runs/scaled/el3-n7-leg1 STEP=20000 scenes/scaled/legs.sh el3e-n7   # a family member
#                                               # from the release checkpoint
#   scenes/scaled/legs.sh el3 [LEG]              # order 11 from el3-n7's flow at its release;
#                                               # LEG defaults to 25000 steps (≈ 1.6 h here)
# Needs target/release/coupler (cargo build --release -p coupler). `coupler analyze` on all the
# legs' run.mcap joins them into one run.
set -euo pipefail
cd "$(dirname "$0")/../.."
case=${1:?usage: legs.sh CASE [LEG_STEPS]}
leg=${2:-25000}
scene=scenes/scaled/$case.toml
runs=${RUNS:-runs/scaled}
coupler=${COUPLER:-target/release/coupler}
mkdir -p "$runs"
last=$(ls -d "$runs/$case"-leg*/ 2>/dev/null | sed -n 's|.*-leg\([0-9][0-9]*\)/$|\1|p' | sort -n | tail -1 || true)
next=$(( ${last:-0} + 1 ))
out=$runs/$case-leg$next
end=$(sed -n 's/^steps = \([0-9]*\)/\1/p' "$scene" | head -1)
# the newest step with a checkpoint of both roles in DIR
newest() {
  ls "$1/checkpoints" 2>/dev/null | sed -n 's/^fluid-0*\([0-9][0-9]*\)\.ckpt$/\1/p' | sort -n |
    while read -r s; do if [ -f "$1/checkpoints/particle-$(printf %08d "$s").ckpt" ]; then echo "$s"; fi; done | tail -1
}
if [ -n "${FROM:-}" ]; then
  # a family member: from the release checkpoint of another case's leg
  src=$FROM
  step=${STEP:?with FROM, give STEP: the release step of the case FROM belongs to}
elif [ -n "$last" ]; then
  # the newest checkpoint of any earlier leg (a leg that died before its first keeps none)
  src= step=
  for k in $(seq "$last" -1 1); do
    s=$(newest "$runs/$case-leg$k")
    if [ -n "$s" ]; then src=$runs/$case-leg$k step=$s; break; fi
  done
  [ -n "$step" ] || { echo "no checkpoint in any leg of $case under $runs" >&2; exit 1; }
fi
if [ -n "${step:-}" ]; then
  [ "$step" -lt "$end" ] || { echo "$case is done: step $step of run.steps = $end" >&2; exit 0; }
  echo "leg $next of $case: from step $step of $src, $leg steps, into $out"
  exec "$coupler" run "$scene" --out "$out" --restart "$src/checkpoints" --from "$step" --until $((step + leg))
fi
echo "leg 1 of $case: $leg steps, into $out"
exec "$coupler" run "$scene" --out "$out" --until "$leg"
