#!/usr/bin/env bash
# usage: run.sh NAME|--plot-only  (issue 26: the depth student's distillation replaying every env of a rollout
# (share1) against a random half of them per epoch (share05), 2 M env steps each, from scratch, distilled from the
# published teacher with its view of the pits, on the campaign student's recipe (scripts/campaign_student.sh))
cd "$(dirname "$0")/../../.."  # the repository root
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
if [ "$1" = "--plot-only" ]; then sel=(--plot-only); else sel=(--only "$1"); fi
python scripts/learning_comparison.py --out ~/campaign/distill_share --budget 2000000 \
  --base "--preset proposed_campaign --train.teacher checkpoints/hmap_gt/policy.pt --env.obs.heightmap-floor -0.42 --env.obs.heightmap-pit-value -1.0 --ppo.epochs 1 --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35 --env.curriculum.revisit-focus 0.75 --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16 --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers --train.teacher-mix 0.5 0.2 --train.teacher-mix-iterations 200 --train.save-interval 5 --sim.nthread 1 --train.torch-threads 1 --quiet" \
  --run share1= --run share05="--ppo.sample-share 0.5" "${sel[@]}"
