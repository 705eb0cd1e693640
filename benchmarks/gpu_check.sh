#!/usr/bin/env bash
# GPU check for one NVIDIA GPU (sized for < 10 min on an H100, timeouts included: 200+120+45+200+90 s):
#   1. env steps/s of the `proposed` preset at 4096 envs on MuJoCo Warp: the full env and bare physics;
#   2. the depth ray caster's Warp kernel on the GPU vs numba on the host's cores (4096 images);
#   3. a short training burst of `proposed` at 4096 envs (one warm-up and one timed iteration) with its reward
#      trend; the update takes 1 joint step in 20 (--joint-minibatches 1, docs/model.md) to fit the time;
#   4. a 64-env training run on the GPU that is stopped after 1 iteration and resumed (checkpoints on CUDA);
#   5. the peak GPU memory in use during the training burst.
# Everything runs on the GPU (--train.device auto): physics, the env's torch logic, heightmaps, the depth
# ray caster (--env.depth.caster auto = warp), the networks and the rollouts.
# Last line: gpu_env_steps_per_s=<x> gpu_train_env_steps_per_s=<y> (nan for a step that ran out of time).
# GPU_CHECK_ENVS=16 bash benchmarks/gpu_check.sh runs the same steps small, as a smoke test without a GPU.
set -uo pipefail
N=${GPU_CHECK_ENVS:-4096}
cd "$(dirname "$0")/.."
# the device hosts may be offline: install only what is missing
python -c "import sparsewalk, mujoco_warp" 2>/dev/null || python -m pip install -q -e ".[gpu]" || {
  echo "could not install sparsewalk[gpu] (offline?): carry an environment that has it" >&2; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || echo "no nvidia-smi: no GPU here"
# compile Warp's kernels (minutes on a cold cache) before anything is timed; later processes load them
timeout 200 sparsewalk bench env --preset proposed --terrain mixed --num-envs 8 --backend warp --steps 2 \
  --repeats 1 >/dev/null || echo "kernel warm-up did not finish in 200 s" >&2
echo "warm-up done at ${SECONDS} s"
env_out=$(timeout 120 sparsewalk bench env --preset proposed --terrain mixed --num-envs "$N" --backend warp \
  --steps 30 --repeats 3 | tee /dev/stderr | tail -1)
timeout 45 sparsewalk bench depth --num-envs "$N" --repeats 3 --check 8 | grep -E "ms per image|Warp|ms_per" || true
mem_log=$(mktemp)  # GPU memory in use, sampled every 0.5 s during the training burst
nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 500 > "$mem_log" 2>/dev/null &
sampler=$!
train_out=$(timeout 200 sparsewalk bench train --preset proposed --num-envs "$N" --backend warp --iterations 1 \
  --joint-minibatches 1 | tee /dev/stderr | tail -1)
kill "$sampler" 2>/dev/null
peak=$(sort -n "$mem_log" | tail -1)
echo "peak GPU memory in use during the training burst: ${peak:-n/a} MiB"
run=$(mktemp -d)
small=(--preset proposed --sim.backend warp --env.num-envs 64 --train.run-dir "$run" --train.save-interval 1)
if timeout 45 sparsewalk train "${small[@]}" --train.max-iterations 1 >/dev/null 2>"$run/err1" &&
   timeout 45 sparsewalk train "${small[@]}" --train.max-iterations 2 --resume >/dev/null 2>"$run/err2"; then
  echo "train + resume on the GPU: ok ($(wc -l < "$run/metrics.jsonl") iterations logged)"
else
  echo "train + resume on the GPU: FAILED"; tail -5 "$run"/err* >&2
fi
echo "gpu_check took ${SECONDS} s"
env_sps=$(echo "$env_out" | sed -nE 's/^env_steps_per_s=([0-9.]+).*/\1/p')
train_sps=$(echo "$train_out" | sed -nE 's/.*train_env_steps_per_s=([0-9.]+).*/\1/p')
echo "gpu_env_steps_per_s=${env_sps:-nan} gpu_train_env_steps_per_s=${train_sps:-nan}"
