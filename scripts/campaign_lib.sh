# Sourced by scripts/campaign_teacher.sh and scripts/campaign_student.sh: thread settings, and the step that
# resumes a campaign run or starts it.
# THREADS (default 0: every core) sets the physics and torch threads; 1 when the two runs share the 2-core host.
THREADS=${THREADS:-0}
if [ "$THREADS" -gt 0 ]; then  # also OpenMP's and numba's pools: an idle OpenMP worker spins on a shared core
  export OMP_NUM_THREADS=$THREADS NUMBA_NUM_THREADS=$THREADS OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
fi

# The campaign curriculum on top of the campaign presets, shared by the teacher (scripts/campaign_teacher.sh, which
# says why each value) and the student's RL fine-tune (scripts/campaign_kickstart.sh); docs/terrain.md has each option.
CAMPAIGN_CURRICULUM=(--env.curriculum.progress-end 1 --env.curriculum.revisit 0.4 --env.curriculum.revisit-focus 0.5
                     --env.curriculum.tile-focus 0.5 --env.curriculum.variants 16
                     --env.curriculum.class-weights 0.7 0.15 0.15 --env.curriculum.arrival-level peers
                     --env.terrain-cfg.beam-level-power 0.7)

# campaign_train RUN_DIR WARM_START ARGS...: resume RUN_DIR exactly when it has a checkpoint (with the warm start it
# was begun from, which --resume requires unchanged); else start it, from the slim policy WARM_START when that
# file exists, and at the curriculum levels it was trained at. ARGS: the recipe, then the caller's extra arguments.
campaign_train() {
  local run_dir=$1 warm=$2
  shift 2
  local common=("$@" --sim.nthread "$THREADS" --train.torch-threads "$THREADS" --train.run-dir "$run_dir")
  if [ -f "$run_dir/checkpoint.pt" ]; then
    local init
    init=$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))["train"]["init_from"])' "$run_dir/config.json")
    exec sparsewalk train "${common[@]}" --resume --train.init-from "$init"
  fi
  if [ -f "$warm" ]; then  # with the curriculum it was at, when the policy records it (policy.pt since session 18)
    local curriculum=()
    if python -c 'import sys, torch; sys.exit("curriculum" not in torch.load(sys.argv[1], weights_only=False))' \
        "$warm"; then
      curriculum=(--train.init-curriculum)
    fi
    exec sparsewalk train "${common[@]}" --train.init-from "$warm" "${curriculum[@]}"
  fi
  exec sparsewalk train "${common[@]}"
}
