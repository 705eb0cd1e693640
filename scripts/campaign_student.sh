#!/usr/bin/env bash
# The campaign's depth student (issue 24, checkpoints/README.md) in one command, for every session: distil the
# paper's model (preset proposed_campaign) from the campaign teacher (checkpoints/campaign/teacher/policy.pt,
# read afresh at every start, so a resumed student follows the teacher committed last).
#   - RUN_DIR has a checkpoint: resume it exactly;
#   - it has none and WARM (default checkpoints/campaign/student/policy.pt) exists: warm-start from that slim
#     policy, for example one whose T-RCr `sparsewalk pretrain` trained (docs/model.md);
#   - neither: start the distillation afresh.
# One PPO epoch per update (--ppo.epochs 1, as rsl_rl's Distillation): 3.5x the env steps/s of 5 epochs on the
# 2-core host (docs/model.md). The teacher acts in a share of the steps that goes 0.5 -> 0.2 over 200 iterations
# (the default 1 -> 0 over 40 left the student alone after 1 M env steps, and its levels sank: checkpoints/README.md).
# THREADS=1 when the teacher shares the host (scripts/campaign_lib.sh).
# Extra arguments go to `sparsewalk train`.
# Run it in the background: nohup scripts/campaign_student.sh > ~/campaign/student.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/campaign_lib.sh
RUN_DIR=${RUN_DIR:-$HOME/campaign/student20}
WARM=${WARM:-checkpoints/campaign/student/policy.pt}
# The labeller. Since session 29 the campaign teacher reads every pit at one depth (env.obs.heightmap_floor -0.42,
# heightmap_pit_value -1.0), and a distillation refuses a teacher whose maps read otherwise than the student's:
# pass the same view (--env.obs.heightmap-floor -0.42 --env.obs.heightmap-pit-value -1.0, which also makes the
# T-RCr's target show every pit at -1.0), or TEACHER=checkpoints/hmap_gt_s19/policy.pt (exact maps; the published
# student's labeller)
TEACHER=${TEACHER:-checkpoints/campaign/teacher/policy.pt}
RECIPE=(--preset proposed_campaign --train.teacher "$TEACHER" --ppo.epochs 1
        --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35 --env.curriculum.revisit-focus 0.75
        --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16 --env.curriculum.class-weights 0.7 0.15 0.15
        --env.curriculum.arrival-level peers --train.save-interval 10
        --train.teacher-mix 0.5 0.2 --train.teacher-mix-iterations 200)
campaign_train "$RUN_DIR" "$WARM" "${RECIPE[@]}" "$@"
