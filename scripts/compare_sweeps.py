"""Sweeps side by side: per sweep report (`sparsewalk eval --terrain all --level -1 --out ...`) its mean success
over every type and level, the lowest level 0-5 cell (which one), success at level 9 per type, and the
reconstruction MAE at levels 5 and 9 averaged over the types (when the policy reconstructs).

    python scripts/compare_sweeps.py LABEL=SWEEP.json [LABEL=SWEEP.json ...] [--cells TYPE:LEVEL ...]

--cells adds a column per named cell (e.g. balance_beams:0). Compare sweeps run on the same tiles (the same
--seed, --robots and --tiles) only; the script says so when they differ.
"""

import argparse
import json

from sparsewalk.config import SWEEP_TYPES as ORDER
from sparsewalk.eval.matrix import sweep_summary

SHORT = {"stepping_stones_low": "low", "stepping_stones_high": "high", "balance_beams": "beams",
         "stepping_beams": "sbeams", "gaps": "gaps"}


def _load(spec: str) -> tuple[str, list[dict]]:
    label, sep, path = spec.partition("=")
    if not sep:
        label, path = spec, spec
    try:
        rows = json.load(open(path))["results"]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"{path}: not a sweep report of `sparsewalk eval --terrain all --level -1` ({e})")
    return label, rows


def summary(rows: list[dict], cells: list[tuple[str, int]]) -> list[str]:
    by = {(r["terrain"], r["level"]): r for r in rows}
    mean = sum(r["success_rate"] for r in rows) / len(rows)
    low = min((r for r in rows if r["level"] <= 5), key=lambda r: r["success_rate"])
    out = [f"{mean:.3f}", f"{low['success_rate']:.2f} ({SHORT.get(low['terrain'], low['terrain'])} L{low['level']})"]
    at_9 = sweep_summary(rows)
    out.append(" / ".join(f"{at_9[t]['at_9']:.2f}" if "at_9" in at_9.get(t, {}) else "-" for t in ORDER))
    for lv in (5, 9):
        m = [r["mae_cm"] for r in rows if r["level"] == lv and "mae_cm" in r]
        out.append(f"{sum(m) / len(m):.2f}" if m else "-")
    out += [f"{by[c]['success_rate']:.2f}" if c in by else "-" for c in cells]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sweeps", nargs="+", help="LABEL=SWEEP.json")
    p.add_argument("--cells", nargs="*", default=[], help="TYPE:LEVEL cells to show, e.g. balance_beams:0")
    a = p.parse_args(argv)
    cells = []
    for c in a.cells:
        t, _, lv = c.partition(":")
        if t not in ORDER or not lv.isdigit():
            raise SystemExit(f"--cells {c!r}: expected TYPE:LEVEL with TYPE one of {', '.join(ORDER)}")
        cells.append((t, int(lv)))
    loaded = [_load(s) for s in a.sweeps]
    tiles = {(r.get("seed"), r.get("robots"), r.get("tiles")) for _, rows in loaded for r in rows}
    if len(tiles) > 1:
        print(f"note: these sweeps ran on different tiles or sizes (seed, robots, tiles): {sorted(tiles, key=str)}")
    head = ["sweep", "mean", "lowest L0-5", "L9 " + "/".join(SHORT[t] for t in ORDER), "MAE L5", "MAE L9"]
    head += [f"{SHORT[t]} L{lv}" for t, lv in cells]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for label, rows in loaded:
        print("| " + " | ".join([label] + summary(rows, cells)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
