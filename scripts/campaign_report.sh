#!/usr/bin/env bash
# The campaign's report (issue 24): `sparsewalk report` over the teacher and student runs, written to docs/report/.
# Each run is assembled in WORK from its run dir (config.json, metrics.jsonl: the training curves) and the policy
# and sweep committed under checkpoints/campaign/ (policy.pt, sweep.json as crossing_report.json), so the report
# shows exactly the published policies. Extra arguments go to `sparsewalk report` (e.g. --no-views).
#   TEACHER_RUN=~/campaign/teacher24 STUDENT_RUN=~/campaign/student_s24 scripts/campaign_report.sh
# A run dir that is gone (the student's online run, since session 22) can be stood in for by a folder with the
# committed config.json and a one-line metrics.jsonl of the policy's iteration and env steps (no curves then).
set -euo pipefail
cd "$(dirname "$0")/.."
TEACHER_RUN=${TEACHER_RUN:-$HOME/campaign/teacher24}
STUDENT_RUN=${STUDENT_RUN:-$HOME/campaign/student_s24}
WORK=${WORK:-$HOME/campaign/report_runs}
runs=()
for kind in teacher student; do
  if [ "$kind" = teacher ]; then run=$TEACHER_RUN; else run=$STUDENT_RUN; fi
  for f in "$run/config.json" "$run/metrics.jsonl" "checkpoints/campaign/$kind/policy.pt" \
           "checkpoints/campaign/$kind/sweep.json"; do
    [ -f "$f" ] || { echo "campaign_report: missing $f (set ${kind^^}_RUN to the run dir)" >&2; exit 2; }
  done
  d=$WORK/campaign_$kind
  mkdir -p "$d"
  cp "$run/config.json" "checkpoints/campaign/$kind/policy.pt" "$d/"
  # the curves up to the committed policy's iteration (the run may have trained on since)
  python - "$run/metrics.jsonl" "$d/policy.pt" "$d/metrics.jsonl" <<'PY'
import json, sys, torch
upto = torch.load(sys.argv[2], weights_only=False, map_location="cpu").get("iteration", 10**12)
rows = [line for line in open(sys.argv[1]) if line.strip() and json.loads(line).get("iteration", 0) <= upto]
open(sys.argv[3], "w").writelines(rows)
PY
  cp "checkpoints/campaign/$kind/sweep.json" "$d/crossing_report.json"
  runs+=("$d")
done
exec sparsewalk report "${runs[@]}" --out docs/report "$@"
