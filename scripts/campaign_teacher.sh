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
RUN_DIR=${RUN_DIR:-$HOME/campaign/teacher38}  # teacher18 (sessions 18-21), teacher22 (22-23) and teacher25 (25)
# were lost with their hosts; teacher24 (session 24) trained on an older beams ladder, teacher26 (session 26) on this
# recipe with beam-level-power 0.5; teacher28 is teacher26b (sessions 26-27, to iteration 443) resumed with the maps'
# floor at -0.42 and later a torso-clearance penalty (lost with its host); teacher29 (session 29) starts from the
# committed policy (teacher26b iteration 175) with every pit shown at one deep-looking depth; teacher30 (sessions
# 30-32, to iteration 1125) went on from teacher29; teacher32h5 (session 32) starts from teacher30 iteration 1125 with
# the actor's maps a cell off in half of the steps; teacher34cb (session 34) from teacher32h5 iteration 350, with
# continuous training beams; teacher35nw (sessions 35-37, to iteration ~1800) from teacher34cb iteration 556, the
# continuous beams narrower; teacher38 (session 38, the home folder was gone) from teacher35nw iteration 1400, the
# committed policy, with the same recipe. If ~/campaign/teacher38 is lost, WARM=checkpoints/campaign/teacher38/policy.pt
# (its iteration 1575, session 42) goes on from where it was swept last.
WARM=${WARM:-checkpoints/campaign/teacher/policy.pt}  # the warm start of a new RUN_DIR
# The recipe on top of the preset; docs/terrain.md says what each curriculum option does and why.
RECIPE=(--preset hmap_gt_campaign "${CAMPAIGN_CURRICULUM[@]}" --env.curriculum.spawn-y-jitter 0.2
        --train.save-interval 25
        # every 25th iteration's slim policy kept in RUN_DIR/policies/ (since session 27): a mean of several snapshots
        # (sparsewalk average) crossed balance beams level 7 far more often than one (checkpoints/README.md)
        --train.keep-policies 25
        # a training-only balance-beams ladder over all of Appendix B's levels: level L is Appendix B's difficulty
        # (L / 9) ** 0.7, i.e. its levels 0, 1.9, 3.1, 4.2, 5.1, 6.0, 6.8, 7.5, 8.3, 9 (docs/terrain.md); the eval
        # keeps Appendix B's tiles. Session 24's ladder began at Appendix B's level ~4.5 and lost level 0; session
        # 25's power 0.5 (levels 0, 3.0, 4.2, ...) did not bring it back. Since session 26: power 0.7, and revisits
        # 0.4 (0.35) with half of their levels drawn uniformly (revisit-focus 0.5, was 0.75). Side by side from the
        # session-25 policy, 4.3 M env steps each, power 0.7 held the easy beams of the unseen tiles a little better
        # than power 0.5, but neither fixed level 0 on shallow pits (docs/terrain.md). (The power, 0.7, is in
        # CAMPAIGN_CURRICULUM, scripts/campaign_lib.sh.)
        # since session 29 (teacher29): every map value below -0.42 m (h(p) - z_base) reads -1.0, so that every pit
        # of Appendix B looks the same, and deep. teacher26b fell on balance beams level 0 with 0.30-0.34 m pits
        # (13 of 20) and crossed the same stones with 0.66-0.70 m pits (1 of 20), and crossed the shallow ones again
        # (1 of 20) when only its maps showed them 0.68 m deep: what it saw toppled it, not the physics. Session
        # 28's floor alone (pits read -0.42, i.e. shallow) did not help in 150 iterations (docs/terrain.md)
        --env.obs.heightmap-floor -0.42 --env.obs.heightmap-pit-value -1.0
        # since session 32 (teacher32h5): in each step half of the envs' actor maps are moved by one 5 cm cell in a
        # random direction (the critic's and every eval's stay exact). A cell's shift moved the campaign teachers'
        # actions 1.6-2.1 times as far as those of session 19's teacher, which the depth student could follow and
        # they not (docs/model.md, "Session 32"); after 250 iterations the shift moved them 22-35 % less and the
        # sweep held (mean 0.936, milestone A at 100 x 4)
        --env.obs.heightmap-shift 0.5
        # since session 34 (teacher34cb): 30 % of the balance-beam tiles are one continuous beam, 0.7 -> 0.175 m wide
        # over the levels. Appendix B's rows close into one beam only at level 9, which the curriculum never
        # reached, and the teacher that crossed level 7 fell off any continuous flat beam under 0.6 m (17 of 20 at
        # 0.5 m); after 275 iterations it crossed a 0.3 m one in 20 of 20 (docs/terrain.md)
        --env.terrain-cfg.beam-continuous-share 0.3
        # since session 35 (teacher35nw): those beams 0.45 -> 0.15 m wide. At its curriculum's beams level (about 6.2
        # on the ladder, difficulty 0.77) the 0.7 -> 0.175 m range trained 0.30 m beams, and after 525 iterations the
        # teacher crossed a flat 0.22 m beam in 16 of 20 runs and Appendix B's level-9 width, 0.175 m, in 0 of 20;
        # this range trains 0.22 m there and ends below 0.175 m
        --env.terrain-cfg.beam-continuous-width 0.45 0.15)
campaign_train "$RUN_DIR" "$WARM" "${RECIPE[@]}" "$@"
