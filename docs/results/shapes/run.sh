#!/bin/bash
# usage: run.sh OUT.jsonl
cd "$(dirname "$0")/../../.."
export MUJOCO_GL=egl
for goal in holding find-and-tray-stack stack; do
  for seed in 0 1 2 3 4 5 6 7; do
    python -m experiments.episode --goal $goal --difficulty 4 --seed $seed --family mixed --backend mujoco --json 2>>"$1.log" | tail -1 >> "$1"
  done
done
