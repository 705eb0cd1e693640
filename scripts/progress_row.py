"""One row of the campaign's progress table (checkpoints/README.md) from a sweep report and its run's metrics.

    python scripts/progress_row.py SWEEP.json METRICS.jsonl [LABEL]

Prints a Markdown row: iteration, env steps, training wall-clock, per type the lowest success over levels
0-5 and the success at level 9, success on shallow (< 0.4 m) and deep (> 0.6 m) pits at levels 0-5, and the
milestone reached (A: >= 0.8 at every level 0-5 of every type; B: >= 0.9 at level 9 of every type).
A sweep of a policy with a reconstructor (its rows have ``mae_cm``) adds a column: the reconstruction MAE at
level 5 and level 9, averaged over the types (against the exact terrain, ``mae_exact_cm``, when the sweep has
it); the student's milestone A also needs it <= 6 cm at level 5 (B's bar, within 1.5x of the paper's Table 2 at
level 9, is per type and left to its own table).
"""

import json
import sys

from sparsewalk.config import SWEEP_TYPES as ORDER
from sparsewalk.eval.matrix import pit_split, sweep_summary


def main() -> None:
    sweep, metrics = sys.argv[1], sys.argv[2]
    label = sys.argv[3] if len(sys.argv) > 3 else ""
    rows = json.load(open(sweep))["results"]
    last = [json.loads(x) for x in open(metrics) if x.strip()][-1]
    summ = sweep_summary(rows)
    pits = pit_split(rows)
    cells = [f"{summ[t].get('min_0_5', float('nan')):.2f} / {summ[t].get('at_9', float('nan')):.2f}" for t in ORDER]
    a = all(summ[t].get("min_0_5", 0) >= 0.8 for t in ORDER)
    mae = ""
    if rows and all("mae_cm" in r for r in rows):
        # against the terrain itself (Table 2's MAE) when the student's maps show pits another way
        key = "mae_exact_cm" if all("mae_exact_cm" in r for r in rows) else "mae_cm"
        at = {lv: [r[key] for r in rows if r["level"] == lv] for lv in (5, 9)}
        m5, m9 = (sum(v) / len(v) if v else float("nan") for v in (at[5], at[9]))
        mae = f" {m5:.2f} / {m9:.2f} cm |"
        a = a and m5 <= 6.0
    b = a and all(summ[t].get("at_9", 0) >= 0.9 for t in ORDER)
    milestone = "B" if b else "A" if a else "none"
    print(f"| {label} | {last['iteration']} | {last['env_steps'] / 1e6:.2f} M | {last['wall_time'] / 3600:.1f} h | "
          + " | ".join(cells)
          + f" | {pits['shallow_success']:.2f} ({pits['shallow_tiles']}) / {pits['deep_success']:.2f} "
            f"({pits['deep_tiles']}) |{mae} {milestone} |")


if __name__ == "__main__":
    main()
