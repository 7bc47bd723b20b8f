#!/usr/bin/env bash
# Side-by-side rounds of the DEM anchor and LAMMPS on this machine (particle-proc/BENCHMARKS.md).
# usage: particle-proc/benches/side_by_side.sh [rounds] [path to lammps-dense.in]
#        particle-proc/benches/side_by_side.sh --concurrent [rounds] [path to lammps-dense.in]
# Per round, 1 thread / rank then 2: our four anchor cases (impulse and verlet, normal and
# friction), then LAMMPS gran/hooke and gran/hooke/history on the same deck; 1-thread / 1-rank
# runs pinned to core 0. Each line gives particle-steps per second over the 1 000 timed steps /
# over the fastest 100-step block (LAMMPS: the deck's 1 000-step run split into ten runs of 100
# with `pre no post no`, so that both codes report the same two figures).
# --concurrent: per round and law, our verlet case and the matching LAMMPS style on one core
# each at the same time (then with the cores swapped), so that both see the same load.
set -euo pipefail
cd "$(dirname "$0")/../.."
concurrent=0
if [ "${1:-}" = --concurrent ]; then
  concurrent=1
  shift
fi
rounds=${1:-3}
deck=$(realpath "${2:?usage: side_by_side.sh [--concurrent] [ROUNDS] LAMMPS_DECK}")
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo bench -p particle-proc --bench dem --no-run 2>&1 | grep -E "^error" -A5 || true
bin=$(ls -t "$CARGO_TARGET_DIR"/release/deps/dem-* | grep -v '\.d$' | head -1)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
blocks="run 100 post no"
for _ in 2 3 4 5 6 7 8 9 10; do blocks="$blocks\nrun 100 pre no post no"; done
sed "s/^run  *1000$/$blocks/" "$deck" > "$work/blocks.in"
grep -q "pre no post no" "$work/blocks.in" || { echo "deck $deck: no 'run 1000' line to split" >&2; exit 1; }
lammps() { # ranks style [core] -> "mean / best" M particle-steps/s
  local out
  if [ "$1" = 1 ]; then
    out=$(cd "$work" && taskset -c "${3:-0}" lmp -in blocks.in -var n 20 -var style "$2" -log none 2>&1)
  else
    out=$(cd "$work" && mpirun --allow-run-as-root -np "$1" lmp -in blocks.in -var n 20 -var style "$2" -log none 2>&1)
  fi
  echo "$out" | grep "Loop time" | tail -10 |
    awk '{t += $4; if (b == 0 || $4 < b) b = $4} END {printf "%.2f M / %.2f M", 1000*32000/t/1e6, 100*32000/b/1e6}'
}
ours() { # threads [law core] -> the anchor lines of our bench
  if [ "$1" = 1 ]; then
    taskset -c "${3:-0}" "$bin" 20 anchor t1 ${2:-}
  else
    "$bin" 20 anchor "t$1"
  fi | grep "| anchor" | awk -F'|' '{print "particle-proc" $2 "|" $4 "/" $5}'
}
if [ "$concurrent" = 1 ]; then
  for r in $(seq "$rounds"); do
    for law in normal friction; do
      style=gran/hooke
      [ "$law" = friction ] && style=gran/hooke/history
      for cores in "0 1" "1 0"; do
        set -- $cores
        echo "## round $r, $law, ours on core $1, LAMMPS on core $2, $(date -u +%H:%M) UTC, load $(cut -d' ' -f1 /proc/loadavg)"
        ours 1 "verlet $law" "$1" > "$work/ours.txt" &
        lammps 1 "$style" "$2" > "$work/lammps.txt" &
        wait
        cat "$work/ours.txt"
        echo "LAMMPS $style: $(cat "$work/lammps.txt")"
      done
    done
  done
  exit 0
fi
for r in $(seq "$rounds"); do
  for t in 1 2; do
    echo "## round $r, $t thread(s) / rank(s), $(date -u +%H:%M) UTC, load $(cut -d' ' -f1 /proc/loadavg)"
    ours "$t"
    echo "LAMMPS gran/hooke: $(lammps "$t" gran/hooke)"
    echo "LAMMPS gran/hooke/history: $(lammps "$t" gran/hooke/history)"
  done
done
