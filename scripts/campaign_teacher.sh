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
RUN_DIR=${RUN_DIR:-$HOME/campaign/teacher24}  # teacher18 (sessions 18-21) and teacher22 (22-23) were lost with their hosts
# The recipe on top of the preset; docs/terrain.md says what each curriculum option does and why.
RECIPE=(--preset hmap_gt_campaign --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35
        --env.curriculum.revisit-focus 0.75 --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16
        --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers
        --env.curriculum.spawn-y-jitter 0.2 --train.save-interval 25
        # since session 24, a training-only balance-beams ladder twice as fine, over Appendix B's levels ~4.5-9:
        # the rows start 0.25 m apart (0.5) with 0.3 m stones (0.4) and 0.25 m gaps (0.1), and still close into
        # the 0.175 m beam at level 9 (docs/terrain.md); the eval keeps Appendix B's tiles
        --env.terrain-cfg.beam-width 0.3 0.175 --env.terrain-cfg.beam-row-offset 0.25 0.0
        --env.terrain-cfg.beam-stone-gap 0.25 0.4)
campaign_train "$RUN_DIR" checkpoints/campaign/teacher/policy.pt "${RECIPE[@]}" "$@"
