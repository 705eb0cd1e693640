"""Terrain type x level matrices of a crossing eval: a PNG heatmap and Markdown tables.

The rows are the dicts :func:`sparsewalk.eval.crossing.evaluate_crossing` returns (keys used: ``terrain``,
``level``, ``success_rate``, ``traversal_rate``, ``robots``, ``tiles``). Rows keep the order in which the
terrain types first appear; columns are the levels 0-9 in the picture and the levels present in the tables.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sparsewalk.config import NUM_LEVELS

METRICS = (("success_rate", "success rate"), ("traversal_rate", "traversal rate"))


def _types(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r["terrain"] for r in rows))


def _grid(rows: list[dict], key: str, levels: list[int]) -> np.ndarray:
    """(types, levels) array of ``key``; NaN where no row has that type and level (the last row wins)."""
    types = _types(rows)
    grid = np.full((len(types), len(levels)), np.nan)
    for r in rows:
        if r["level"] in levels:
            grid[types.index(r["terrain"]), levels.index(r["level"])] = float(r[key])
    return grid


def _sizes(rows: list[dict]) -> str:
    robots = sorted({int(r["robots"]) for r in rows})
    tiles = sorted({int(r["tiles"]) for r in rows})
    def span(v: list[int]) -> str:
        return str(v[0]) if len(v) == 1 else f"{v[0]}-{v[-1]}"

    return f"{span(robots)} robots x {span(tiles)} tiles per cell"


def plot_matrix(rows: list[dict], out: Path, title: str) -> Path:
    """Write a PNG with two heatmaps side by side, success and traversal rate (rows: terrain types in the
    order evaluated, columns: levels 0-9), every cell annotated, colour scale fixed to 0..1, missing cells
    grey. ``title`` (e.g. the checkpoint) goes on top, with the robots x tiles of the evals under it."""
    if not rows:
        raise ValueError("plot_matrix: no rows to plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    types = _types(rows)
    levels = list(range(NUM_LEVELS))
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="#d0d0d0")
    label_w = 0.075 * max(len(t) for t in types) + 0.4  # inches for the row labels
    cell = 0.52
    panel_w, panel_h = cell * len(levels), cell * len(types)
    fig_w = label_w + 2 * panel_w + 0.35 + 1.0  # labels, two panels, the gap, the colour bar
    fig_h = panel_h + 1.45
    fig, axes = plt.subplots(1, 2, figsize=(fig_w, fig_h), sharey=True, layout="constrained")
    im = None
    for ax, (key, name) in zip(axes, METRICS):
        grid = _grid(rows, key, levels)
        im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0.0, vmax=1.0, aspect="equal",
                       interpolation="nearest")
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                v = grid[i, j]
                if np.isfinite(v):
                    ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7.5,
                            color="white" if v < 0.2 or v > 0.85 else "black")
        ax.set_title(name, fontsize=10)
        ax.set_xticks(range(len(levels)), [str(lv) for lv in levels], fontsize=8)
        ax.set_xlabel("level", fontsize=9)
        ax.set_yticks(range(len(types)), types, fontsize=8)
        ax.tick_params(length=0)
        ax.set_xticks(np.arange(len(levels) + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(len(types) + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="white", linewidth=1.0)
        ax.tick_params(which="minor", length=0)
        for s in ax.spines.values():
            s.set_visible(False)
    cb = fig.colorbar(im, ax=list(axes), fraction=0.04, pad=0.02, shrink=0.9)
    cb.ax.tick_params(labelsize=8)
    fig.suptitle(f"{title}\n{_sizes(rows)} (grey: not evaluated)", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def report_paths(out_prefix: Path) -> tuple[Path, Path]:
    """``PREFIX.json`` and ``PREFIX.md`` of an eval's ``--out PREFIX``. A prefix that ends in .json or .md stands
    for both files; any other dot is part of the name (``sweep_gt0.3`` -> ``sweep_gt0.3.json``, not
    ``sweep_gt0.json``)."""
    out_prefix = Path(out_prefix)
    name = out_prefix.stem if out_prefix.suffix in (".json", ".md") else out_prefix.name
    return out_prefix.with_name(name + ".json"), out_prefix.with_name(name + ".md")


def matrix_path(report: Path) -> Path:
    """``<prefix>_matrix.png`` beside a crossing report ``<prefix>.json`` (or beside the prefix itself)."""
    jp, _ = report_paths(report)
    return jp.with_name(jp.stem + "_matrix.png")


def plot_matrix_from_json(json_path: str | Path, out: str | Path | None = None) -> Path:
    """Rebuild the matrix PNG of an existing crossing report (``{"checkpoint": ..., "results": [...]}``);
    ``out`` defaults to ``<prefix>_matrix.png`` next to ``<prefix>.json``."""
    json_path = Path(json_path)
    data = json.loads(json_path.read_text())
    return plot_matrix(data["results"], Path(out) if out else matrix_path(json_path),
                       str(data.get("checkpoint", json_path.stem)))


def matrix_markdown(rows: list[dict]) -> str:
    """Two compact Markdown tables, success rate then traversal rate: a row per terrain type (in the order
    evaluated), a column per level present, values to 2 decimals, "—" where a type was not evaluated."""
    levels = sorted({int(r["level"]) for r in rows})
    types = _types(rows)
    out = []
    for key, name in METRICS:
        grid = _grid(rows, key, levels)
        out += [f"**{name.capitalize()}** ({_sizes(rows)})", "",
                "| terrain | " + " | ".join(str(lv) for lv in levels) + " |",
                "| --- |" + " --- |" * len(levels)]
        for t, vals in zip(types, grid):
            out.append(f"| {t} | " + " | ".join(f"{v:.2f}" if np.isfinite(v) else "—" for v in vals) + " |")
        out.append("")
    return "\n".join(out)


def sweep_summary(rows: list[dict], easy: int = 5, hard: int = 9) -> dict[str, dict[str, float]]:
    """Per type: the lowest success over levels 0-``easy`` and the success at level ``hard`` (the campaign's
    progress table), where those cells were evaluated."""
    out: dict[str, dict[str, float]] = {}
    for t in _types(rows):
        cells = {r["level"]: float(r["success_rate"]) for r in rows if r["terrain"] == t}
        low = [v for lv, v in cells.items() if lv <= easy]
        out[t] = {**({f"min_0_{easy}": min(low)} if low else {}), **({f"at_{hard}": cells[hard]} if hard in cells else {})}
    return out


def pit_split(rows: list[dict], max_level: int = 5, shallow: float = 0.4, deep: float = 0.6) -> dict[str, float]:
    """Success over levels 0-``max_level`` on tiles whose pit is shallower than ``shallow`` and deeper than
    ``deep`` [m] (Appendix B draws 0.3-0.7 m), robot-weighted, with the tile counts. A report from before the
    tiles recorded their pit depth has them rebuilt from the eval's seed: the crossing eval's tiles are
    ``generate(type, level, TerrainConfig(), default_rng(seed))`` drawn in order."""
    from sparsewalk.config import TerrainConfig
    from sparsewalk.terrain.generators import generate

    acc = {"shallow": [0.0, 0, 0], "deep": [0.0, 0, 0]}  # successes, robots, tiles
    for r in rows:
        if r["level"] > max_level:
            continue
        tiles = sorted(r["per_tile"].items(), key=lambda kv: int(kv[0]))
        if any("pit_depth" not in v for _, v in tiles):
            rng = np.random.default_rng(r["seed"])
            pits = [generate(r["terrain"], r["level"], TerrainConfig(), rng).pit_depth for _ in range(int(r["tiles"]))]
        for t, v in tiles:
            p = v["pit_depth"] if "pit_depth" in v else pits[int(t)]
            side = "shallow" if p < shallow else "deep" if p > deep else None
            if side:
                a = acc[side]
                a[0] += v["success_rate"] * v["robots"]
                a[1] += v["robots"]
                a[2] += 1
    return {f"{k}_success": (a[0] / a[1] if a[1] else float("nan")) for k, a in acc.items()} | {
        f"{k}_tiles": a[2] for k, a in acc.items()}
