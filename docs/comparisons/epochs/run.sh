#!/usr/bin/env bash
# usage: run.sh NAME|--plot-only  (issue 26: 5 epochs against 2 epochs + map encoder, 5 M env steps each)
cd "$(dirname "$0")/../../.."  # the repository root
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
if [ "$1" = "--plot-only" ]; then sel=(--plot-only); else sel=(--only "$1"); fi
python scripts/learning_comparison.py --out ~/campaign/epochs_cmp --budget 5000000 \
  --base "--preset hmap_gt --train.init-from checkpoints/flat_blind/policy.pt --env.commands.lin-vel-x 0.4 1.0 --env.commands.heading-gain 1.0 --env.curriculum.spawn-on-track 0.25 --env.curriculum.progress-start 0 --env.curriculum.progress-end 300 --env.termination.foot-in-pit 0.15 --train.save-interval 10 --sim.nthread 1 --train.torch-threads 1 --quiet" \
  --run e5= --run e2enc="--ppo.epochs 2 --ppo.map-encoder 128 64" "${sel[@]}"
