#!/usr/bin/env bash
# One DAgger round of the depth student's offline distillation (docs/model.md, "Offline distillation of the whole
# student"): record 200,000 env steps with the latest student driving a share of the steps and the teacher's
# actions as labels, then train the student on that recording and the latest other ones, in one process.
#   SEED    tile seed of the new recording (required: one per round, never reused)
#   STUDENT the student to start from and to drive (default: the newest ~/campaign/pretrain/student_r*.pt, else
#           checkpoints/campaign/student/policy.pt)
#   TEACHER the labeller (default checkpoints/hmap_gt_s19/policy.pt, session 19's hmap_gt: the campaign teacher at
#           iteration 228, which rounds 1-5 and 7 used; round 6 tried the campaign's iteration 1309 and fell from 0.70
#           to 0.42 mean success, docs/model.md; in session 25 one epoch of the session-24 campaign teacher's labels
#           took the published student from 0.825 to 0.728; in session 27 four epochs of session 26's campaign teacher's
#           labels, unaveraged, took it to 0.345 on the seed-2 tiles, 0.05 on low stones level 1 even with the
#           ground-truth map; in session 32 three epochs of the published hmap_gt's labels, read through the exact
#           maps, took it to 0.369: its actions move twice as far with a one-cell map error, docs/model.md). A
#           teacher whose maps read the pits more coarsely than the student's reads the student's maps its own way.
#           Every recording trained on is relabelled by it (--relabel), whichever teacher recorded it.
#   SHARE   share of the steps the student drives (default 0.9)
#   EPOCHS  passes over the recordings (default 8; an epoch of 3 recordings is about 9 min on one core); 0: record
#           only (rounds in parallel on both cores, then one training run over them all)
#   KEEP    how many recordings to train on, the new one included (default 3; each holds about 1.7 GB in memory,
#           mapped from its file since session 22: 4.2 GB before)
#   THREADS torch, numba and physics threads (default 1: the teacher run has the other core)
#   The edge weight of T-RCr's loss (`--model.recon-edge-weight`, docs/model.md "Session 24") is the student's own:
#   the session-24 student was trained with 3 and passes it on; RECON_EDGE_WEIGHT=W overrides it.
# After a round, average it with the student it started from, 2:1 (sparsewalk average --checkpoints OLD OLD NEW):
# in session 23 every round alone was worse online than its start, the 1:1 mean better, the 2:1 mean best. In
# session 24 three such rounds in a row (each recorded by the last mean) ended worse than they began (0.770 against
# 0.825): sweep every mean before the next round starts from it. In session 25 all three rounds from the published
# student (0.825) came out lower (0.728-0.794): the student is near what hmap_gt's labels give (docs/model.md).
# Writes ~/campaign/pretrain/rec_s$SEED.pt and student_r$SEED.pt (+ .json, after every epoch). Run it in the
# background: SEED=31 nohup scripts/campaign_dagger.sh > ~/campaign/dagger_s31.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
: "${SEED:?set SEED, the tile seed of the new recording}"
DIR=${DIR:-$HOME/campaign/pretrain}
TEACHER=${TEACHER:-checkpoints/hmap_gt_s19/policy.pt}
SHARE=${SHARE:-0.9} EPOCHS=${EPOCHS:-8} KEEP=${KEEP:-3} THREADS=${THREADS:-1}
export OMP_NUM_THREADS=$THREADS NUMBA_NUM_THREADS=$THREADS OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
mkdir -p "$DIR"
if [ -z "${STUDENT:-}" ]; then
  STUDENT=$(ls -t "$DIR"/student_r*.pt 2>/dev/null | head -1 || true)
  STUDENT=${STUDENT:-checkpoints/campaign/student/policy.pt}
fi
REC=$DIR/rec_s$SEED.pt
[ -e "$REC" ] && { echo "$REC exists: pick a new SEED" >&2; exit 2; }
# the KEEP - 1 newest recordings that hold the student's targets (the DAgger ones and later)
EXTRA=$(python - "$DIR" $((KEEP - 1)) <<'PY'
import sys
from pathlib import Path
from sparsewalk.train.pretrain import Recording
import torch
d, n = Path(sys.argv[1]), int(sys.argv[2])
keep = []
for p in sorted(d.glob("rec_s*.pt"), key=lambda p: p.stat().st_mtime, reverse=True):
    if len(keep) >= n:
        break
    st = torch.load(p, map_location="cpu", weights_only=False, mmap=True)
    if all(st.get(k) is not None for k in Recording.STUDENT_FIELDS):
        keep.append(str(p))
print(",".join(keep))
PY
)
echo "round: teacher $TEACHER, student $STUDENT driving $SHARE, new recording $REC, also training on: ${EXTRA:-none}"
exec sparsewalk pretrain --teacher "$TEACHER" --student "$STUDENT" --driver "$STUDENT" \
  --driver-share "$SHARE" --recording "$REC" ${EXTRA:+--extra-recordings "$EXTRA"} --out "$DIR/student_r$SEED.pt" \
  --envs 500 --steps 400 --tiles 8 --seed "$SEED" --stage student --relabel --epochs "$EPOCHS" --lr 3e-4 --threads "$THREADS" \
  ${RECON_EDGE_WEIGHT:+--recon-edge-weight "$RECON_EDGE_WEIGHT"}
