#!/usr/bin/env bash
# Runs the next leg of a scaled case: continues from the newest checkpoint of its earlier legs
# (runs/scaled/CASE-legK/checkpoints) for at most LEG steps, into runs/scaled/CASE-leg(K+1).
#   scenes/scaled/legs.sh el3 [LEG]          # LEG defaults to 25000 steps (≈ 1.6 h here)
#   FROM=runs/scaled/el3-leg4 STEP=80000 scenes/scaled/legs.sh el3e   # a family member from
#                                               # the EL3 spin-up's release checkpoint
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
last=$(ls -d "$runs/$case"-leg* 2>/dev/null | sed 's/.*-leg//' | sort -n | tail -1 || true)
next=$(( ${last:-0} + 1 ))
out=$runs/$case-leg$next
src=${FROM:-${last:+$runs/$case-leg$last}}
if [ -n "$src" ]; then
  # the newest step with a checkpoint of both roles
  step=${STEP:-$(ls "$src/checkpoints" | sed -n 's/^fluid-0*\([0-9][0-9]*\)\.ckpt$/\1/p' | sort -n |
    while read -r s; do [ -f "$src/checkpoints/particle-$(printf %08d "$s").ckpt" ] && echo "$s"; done | tail -1)}
  [ -n "$step" ] || { echo "no checkpoint in $src/checkpoints" >&2; exit 1; }
  echo "leg $next of $case: from step $step of $src, $leg steps, into $out"
  exec "$coupler" run "$scene" --out "$out" --restart "$src/checkpoints" --from "$step" --until $((step + leg))
fi
echo "leg 1 of $case: $leg steps, into $out"
exec "$coupler" run "$scene" --out "$out" --until "$leg"
