#!/usr/bin/env bash
# The campaign teacher (issue 24, checkpoints/README.md) in one command, for every session:
#   - RUN_DIR has a checkpoint: resume it exactly;
#   - it has none: warm-start RUN_DIR from the committed slim policy (checkpoints/campaign/teacher/policy.pt), or
#     from WARM.
# THREADS=1 when the student shares the host (scripts/campaign_lib.sh).
# Extra arguments go to `sparsewalk train` (e.g. --train.resume-changes NAME after changing a flag below).
# Run it in the background: nohup scripts/campaign_teacher.sh > ~/campaign/teacher.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/campaign_lib.sh
RUN_DIR=${RUN_DIR:-$HOME/campaign/teacher25}  # teacher18 (sessions 18-21) and teacher22 (22-23) were lost with
# their hosts; teacher24 (session 24) trained on the previous beams ladder
WARM=${WARM:-checkpoints/campaign/teacher/policy.pt}  # the warm start of a new RUN_DIR
# The recipe on top of the preset; docs/terrain.md says what each curriculum option does and why.
RECIPE=(--preset hmap_gt_campaign --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35
        --env.curriculum.revisit-focus 0.75 --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16
        --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers
        --env.curriculum.spawn-y-jitter 0.2 --train.save-interval 25
        # since session 25, a training-only balance-beams ladder over all of Appendix B's levels, finer at the hard
        # end: level L is Appendix B's difficulty (L / 9) ** 0.5, i.e. its levels 0, 3.0, 4.2, 5.2, 6.0, 6.7, 7.3,
        # 7.9, 8.5, 9 (docs/terrain.md). Session 24's ladder began at Appendix B's level ~4.5, and the teacher
        # trained on it lost level 0 on the eval's seed-3 tiles (0.50 against 1.00); the eval keeps Appendix B's tiles
        --env.terrain-cfg.beam-level-power 0.5)
campaign_train "$RUN_DIR" "$WARM" "${RECIPE[@]}" "$@"
