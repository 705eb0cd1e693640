#!/usr/bin/env bash
# The campaign's depth student (issue 24, checkpoints/README.md) in one command, for every session: distil the
# paper's model (preset proposed_campaign) from the published teacher (TEACHER, default checkpoints/hmap_gt/policy.pt).
#   - RUN_DIR has a checkpoint: resume it exactly;
#   - it has none and WARM (default checkpoints/campaign/student31/policy.pt) exists: warm-start from that slim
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
RUN_DIR=${RUN_DIR:-$HOME/campaign/student31}
WARM=${WARM:-checkpoints/campaign/student31/policy.pt}
# The labeller: the published teacher (since session 31 teacher29 iteration 400, milestone A at 500 x 10). A
# distillation refuses a teacher whose maps read otherwise than the student's, so the student takes the teacher's
# view of the pits, read from its checkpoint (for hmap_gt every pit at one depth: env.obs.heightmap_floor -0.42,
# heightmap_pit_value -1.0, which also makes T-RCr's target show every pit at -1.0; for
# TEACHER=checkpoints/hmap_gt_s19/policy.pt, the published student's labeller, the exact maps).
TEACHER=${TEACHER:-checkpoints/hmap_gt/policy.pt}
read -r FLOOR PIT < <(python -c 'import sys; from sparsewalk.train.checkpoint import load
o = load(sys.argv[1])["config_obj"].env.obs; print(o.heightmap_floor, o.heightmap_pit_value)' "$TEACHER")
VIEW=(--env.obs.heightmap-floor "$FLOOR")
if [ "$PIT" != None ]; then VIEW+=(--env.obs.heightmap-pit-value "$PIT"); fi
# Half the envs replayed per epoch (--ppo.sample-share 0.5): 1.55x the env steps/s, 1-5 % higher losses at the same
# env steps over 2 M (docs/comparisons/distill_share); student31 began as that comparison's half-replay arm.
RECIPE=(--preset proposed_campaign --train.teacher "$TEACHER" --ppo.epochs 1 --ppo.sample-share 0.5 "${VIEW[@]}"
        --env.curriculum.progress-end 1 --env.curriculum.revisit 0.35 --env.curriculum.revisit-focus 0.75
        --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16 --env.curriculum.class-weights 0.7 0.15 0.15
        --env.curriculum.arrival-level peers --train.save-interval 5 --train.keep-policies 25
        --train.teacher-mix 0.5 0.2 --train.teacher-mix-iterations 200)
campaign_train "$RUN_DIR" "$WARM" "${RECIPE[@]}" "$@"
