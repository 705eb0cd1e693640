#!/usr/bin/env bash
# The depth student's RL fine-tune (issue 24, docs/model.md "Session 33"): PPO from the distilled student, its own
# sampled actions on all four types with the campaign curriculum, kickstarted by its labeller (session 19's teacher,
# --train.teacher-coef 1: the loss adds 1 x the MSE of its action means to the teacher's).
#   - RUN_DIR has a checkpoint: resume it exactly;
#   - it has none: warm-start from WARM (default the committed slim policy of this run,
#     checkpoints/campaign/student_ks/policy.pt), or, when that is missing, from the published student with its
#     action std set to 0.25 (the copy goes to ~/campaign/init/student_std025.pt).
# THREADS=1 when the teacher shares the host (scripts/campaign_lib.sh). Extra arguments go to `sparsewalk train`.
# Run it in the background: nohup scripts/campaign_kickstart.sh > ~/campaign/student33ks.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/campaign_lib.sh
RUN_DIR=${RUN_DIR:-$HOME/campaign/student38ks}  # student33ks (sessions 33-37, to iteration ~640) was lost with
# the home folder; student38ks goes on from its iteration 600, the committed policy
WARM=${WARM:-checkpoints/campaign/student_ks/policy.pt}
if [ ! -f "$RUN_DIR/checkpoint.pt" ] && [ ! -f "$WARM" ]; then
  # the published student trained with the teacher's std (about 0.5), which it never acted with: at that noise
  # PPO's rollouts fall far more often than its mean does (docs/model.md, "Session 33")
  WARM=$HOME/campaign/init/student_std025.pt
  mkdir -p "$(dirname "$WARM")"
  python - "$WARM" <<'EOF'
import math, sys, torch
s = torch.load("checkpoints/campaign/student/policy.pt", weights_only=False)
s["policy"]["log_std"] = torch.full_like(s["policy"]["log_std"], math.log(0.25))
torch.save(s, sys.argv[1])
EOF
fi
# The teacher's curriculum (CAMPAIGN_CURRICULUM) without its lateral spawn jitter, which the student never trained
# with; AdaSmpl capped at 0.5 (docs/model.md, run 8) and the edge-weighted map loss of its rounds.
RECIPE=(--preset proposed_campaign --ppo.epochs 2 --ppo.sample-share 0.5 "${CAMPAIGN_CURRICULUM[@]}"
        --model.adasmpl-max-p 0.5 --model.recon-edge-weight 3 --train.save-interval 5 --train.keep-policies 25
        --train.teacher checkpoints/hmap_gt_s19/policy.pt --train.teacher-coef 1.0 --train.teacher-mix 0 0)
campaign_train "$RUN_DIR" "$WARM" "${RECIPE[@]}" "$@"
