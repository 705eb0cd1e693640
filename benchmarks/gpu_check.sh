#!/usr/bin/env bash
# GPU check for one NVIDIA GPU (sized for < 10 min on an H100):
#   1. env steps/s of the `proposed` preset at 4096 envs on MuJoCo Warp: the full env and bare physics;
#   2. a short training burst of `proposed` at 4096 envs (3 timed iterations) with its reward trend;
#   3. GPU memory in use.
# Last line: gpu_env_steps_per_s=<x> gpu_train_env_steps_per_s=<y>
# Note: physics runs on the GPU; the env's torch logic, heightmaps and the depth ray caster run on the CPU.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q -e ".[gpu]"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
env_out=$(timeout 240 sparsewalk bench env --preset proposed --terrain mixed --num-envs 4096 --backend warp \
  --steps 30 --repeats 3 | tee /dev/stderr | tail -1)
train_out=$(timeout 300 sparsewalk bench train --preset proposed --num-envs 4096 --backend warp --iterations 3 \
  | tee /dev/stderr | tail -1)
nvidia-smi --query-gpu=memory.used --format=csv,noheader
env_sps=$(echo "$env_out" | sed -E 's/^env_steps_per_s=([0-9.]+).*/\1/')
train_sps=$(echo "$train_out" | sed -E 's/.*train_env_steps_per_s=([0-9.]+).*/\1/')
echo "gpu_env_steps_per_s=${env_sps} gpu_train_env_steps_per_s=${train_sps}"
