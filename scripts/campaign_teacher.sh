#!/usr/bin/env bash
# The campaign teacher (issue 24, checkpoints/README.md) in one command, for every session:
#   - RUN_DIR has a checkpoint: resume it exactly (with the warm start it was begun from, which --resume
#     requires unchanged);
#   - it has none: warm-start RUN_DIR from the committed slim policy (checkpoints/campaign/teacher/policy.pt).
# THREADS (default 0: every core) sets the physics and torch threads, 1 when the student shares the host.
# Extra arguments go to `sparsewalk train` (e.g. --train.resume-changes NAME after changing a flag below).
# Run it in the background: nohup scripts/campaign_teacher.sh > ~/campaign/teacher.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
RUN_DIR=${RUN_DIR:-$HOME/campaign/teacher18}
THREADS=${THREADS:-0}
if [ "$THREADS" -gt 0 ]; then  # also OpenMP's and numba's pools: an idle OpenMP worker spins on a shared core
  export OMP_NUM_THREADS=$THREADS NUMBA_NUM_THREADS=$THREADS
fi
# The recipe on top of the preset; docs/terrain.md says what each curriculum option does and why.
RECIPE=(--preset hmap_gt_campaign --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35
        --env.curriculum.revisit-focus 0.75 --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16
        --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers
        --train.save-interval 25 --sim.nthread "$THREADS" --train.torch-threads "$THREADS")
if [ -f "$RUN_DIR/checkpoint.pt" ]; then
  init=$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))["train"]["init_from"])' "$RUN_DIR/config.json")
  exec sparsewalk train "${RECIPE[@]}" --train.run-dir "$RUN_DIR" --resume --train.init-from "$init" "$@"
fi
exec sparsewalk train "${RECIPE[@]}" --train.run-dir "$RUN_DIR" \
  --train.init-from checkpoints/campaign/teacher/policy.pt "$@"
