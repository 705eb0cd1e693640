#!/usr/bin/env bash
# GPU check for one NVIDIA GPU (sized for < 10 min on an H100):
#   1. env steps/s of the `proposed` preset at 4096 envs on MuJoCo Warp: the full env and bare physics;
#   2. a short training burst of `proposed` at 4096 envs (one warm-up and one timed iteration) with its reward
#      trend; the update takes 1 joint step in 20 (--joint-minibatches 1, docs/model.md) to fit the time;
#   3. GPU memory in use.
# Last line: gpu_env_steps_per_s=<x> gpu_train_env_steps_per_s=<y> (nan for a step that ran out of time).
# Note: physics runs on the GPU; the env's torch logic, heightmaps, the depth ray caster and the networks run
# on the CPU, so the figures are bound by the host's cores.
set -uo pipefail
cd "$(dirname "$0")/.."
# the device hosts may be offline: install only what is missing
python -c "import sparsewalk, mujoco_warp" 2>/dev/null || python -m pip install -q -e ".[gpu]" || {
  echo "could not install sparsewalk[gpu] (offline?): carry an environment that has it" >&2; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
env_out=$(timeout 200 sparsewalk bench env --preset proposed --terrain mixed --num-envs 4096 --backend warp \
  --steps 30 --repeats 3 | tee /dev/stderr | tail -1)
train_out=$(timeout 330 sparsewalk bench train --preset proposed --num-envs 4096 --backend warp --iterations 1 \
  --joint-minibatches 1 | tee /dev/stderr | tail -1)
nvidia-smi --query-gpu=memory.used --format=csv,noheader
env_sps=$(echo "$env_out" | sed -nE 's/^env_steps_per_s=([0-9.]+).*/\1/p')
train_sps=$(echo "$train_out" | sed -nE 's/.*train_env_steps_per_s=([0-9.]+).*/\1/p')
echo "gpu_env_steps_per_s=${env_sps:-nan} gpu_train_env_steps_per_s=${train_sps:-nan}"
