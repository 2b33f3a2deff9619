#!/usr/bin/env bash
# How inpainting keeps its source and joins what it regenerates, over a fixed set
# of edits and seeds: `salad edit --kind inpaint` prints the distance of the kept
# frames and parts from the source and the jerk at each seam; this runs the set and
# prints one line per edit and seed. Usage: scripts/eval/inpaint-metrics.sh [MODEL] [SALAD] [EXTRA ARGS...]
set -euo pipefail
model=${1:-web/model}
salad=${2:-target/release/salad}
shift $(( $# < 2 ? $# : 2 ))
extra=("$@")
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
run() { # name, then salad edit arguments
    local name=$1; shift
    for seed in 0 1 2; do
        local r
        r=$("$salad" edit --kind inpaint --model "$model" --seed "$seed" --out "$out/x.json" "${extra[@]}" "$@" | grep -v '^wrote' | tr '\n' ';')
        echo "$name seed $seed: $r"
    done
}
run "keep legs and root, wave" --prompt "a person walks forward" --target "a person walks forward and waves with the right hand" --keep-parts lower --seconds 6
run "keep both arms, run" --prompt "a person raises both arms" --target "a person runs forward" --keep-parts arms --seconds 4
run "keep 0-2 s, sit down" --prompt "a person walks forward" --target "a person sits down" --keep-frames 0-40 --seconds 6
run "keep 0-2 s, jump" --prompt "a person walks forward" --target "a person jumps up" --keep-frames 0-40 --seconds 4
run "in-between 0-2 s and 4-6 s, turn" --prompt "a person walks forward" --target "a person turns around" --keep-frames 0-40,80-120 --seconds 6
