#!/usr/bin/env bash
# The campaign teacher (issue 24, checkpoints/README.md) in one command, for every session:
#   - RUN_DIR has a checkpoint: resume it exactly;
#   - it has none: warm-start RUN_DIR from the committed slim policy (checkpoints/campaign/teacher/policy.pt).
# THREADS=1 when the student shares the host (scripts/campaign_lib.sh).
# Extra arguments go to `sparsewalk train` (e.g. --train.resume-changes NAME after changing a flag below).
# Run it in the background: nohup scripts/campaign_teacher.sh > ~/campaign/teacher.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/campaign_lib.sh
RUN_DIR=${RUN_DIR:-$HOME/campaign/teacher22}  # teacher18 (sessions 18-21) was lost with its host
# The recipe on top of the preset; docs/terrain.md says what each curriculum option does and why.
RECIPE=(--preset hmap_gt_campaign --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35
        --env.curriculum.revisit-focus 0.75 --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16
        --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers
        --env.curriculum.spawn-y-jitter 0.2 --train.save-interval 25)
campaign_train "$RUN_DIR" checkpoints/campaign/teacher/policy.pt "${RECIPE[@]}" "$@"
