"""Side-by-side learning comparison: train two or more variants of one recipe to the same env-step budget, one
after another, and plot what they learned per env step.

    python scripts/learning_comparison.py --out DIR --budget 5000000 \
        --base "--preset hmap_gt --train.init-from checkpoints/flat_blind/policy.pt --ppo.epochs 3" \
        --run baseline= --run encoder="--ppo.map-encoder 128 64"

Every run is ``sparsewalk train BASE RUN_ARGS --train.run-dir DIR/<name> --train.max-iterations N`` (N whole
PPO iterations reach the budget), so runs share the seed, the curriculum and the start. A run with a
checkpoint resumes; a finished one is skipped. ``--only NAME`` trains that run alone (start one process per run
to train them side by side, one thread each), and the plot then shows every run trained so far.
``DIR/index.md`` and ``DIR/learning.png`` hold the commands and the curves: episode reward, episode length, env
steps/s, and the mean training level per terrain type (for terrain runs). ``--plot-only`` redraws from the run dirs. Pause other work while it runs if the env steps/s
panel is to mean anything (the host has 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

SPARSE = ("stepping_stones_low", "stepping_stones_high", "balance_beams", "stepping_beams", "gaps")
LOSSES = (("loss/action_mse", "action-matching MSE"), ("loss/refined_l1", "reconstruction: refined L1"),
          ("loss/rough_mse", "reconstruction: rough MSE"))
"""The paper model's losses, plotted (log scale) and tabled when the runs log them (the student's distillation)."""


def parse_runs(items: list[str]) -> dict[str, list[str]]:
    runs = {}
    for item in items:
        name, sep, args = item.partition("=")
        if not sep or not name or not name.replace("_", "").replace("-", "").isalnum() or name in runs:
            raise SystemExit(f"invalid --run {item!r}: allowed NAME=ARGS with a new alphanumeric NAME")
        runs[name] = shlex.split(args)
    if len(runs) < 2:
        raise SystemExit("a comparison needs at least two --run NAME=ARGS")
    return runs


def iterations(budget: int, base: list[str], extra: list[str]) -> int:
    """PPO iterations that reach the budget, from the config these arguments resolve to."""
    from sparsewalk.cli import resolve_train_config
    from sparsewalk.experiments import budget_iterations

    cfg = resolve_train_config(base + extra)
    return budget_iterations(budget, cfg.env.num_envs, cfg)


def train(out: Path, name: str, base: list[str], extra: list[str], budget: int) -> list[str]:
    run = out / name
    n = iterations(budget, base, extra)
    cmd = ["sparsewalk", "train", *base, *extra, "--train.run-dir", str(run), "--train.max-iterations", str(n)]
    done = run / "policy.pt"
    if done.exists() and _last_iteration(run) >= n:
        print(f"{name}: done ({n} iterations)", flush=True)
        return cmd
    resume = ["--resume"] if (run / "checkpoint.pt").exists() else []
    print(f"{name}: {' '.join(shlex.quote(c) for c in cmd + resume)}", flush=True)
    subprocess.run(cmd + resume, check=True)
    return cmd


def _metrics(run: Path) -> list[dict]:
    p = run / "metrics.jsonl"
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []


def _last_iteration(run: Path) -> int:
    m = _metrics(run)
    return int(m[-1]["iteration"]) if m else 0


def _smooth(y: list[float], k: int = 5) -> list[float]:
    return [sum(y[max(0, i - k + 1): i + 1]) / len(y[max(0, i - k + 1): i + 1]) for i in range(len(y))]


def plot(out: Path, names: list[str], commands: dict[str, list[str]], budget: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {n: _metrics(out / n) for n in names}
    types = [t for t in SPARSE if any(f"terrain/level_{t}" in m for r in runs.values() for m in r)]
    panels = [("episode/reward", "episode reward"), ("episode/length", "episode length [steps]"),
              ("perf/env_steps_per_s", "env steps/s")] + [(f"terrain/level_{t}", f"level: {t}") for t in types]
    losses = [(k, t) for k, t in LOSSES if any(k in m for r in runs.values() for m in r)]
    panels += losses
    cols = 4
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
    for ax, (key, title) in zip(axes.flat, panels):
        for k, (n, ms) in enumerate(runs.items()):
            pts = [(m["env_steps"] / 1e6, m[key]) for m in ms if isinstance(m.get(key), (int, float))
                   and math.isfinite(m[key])]
            if pts:
                ax.plot([p[0] for p in pts], _smooth([p[1] for p in pts]), color=f"C{k}", label=n)
        ax.set_title(title, fontsize=9)
        if key.startswith("loss/"):
            ax.set_yscale("log")
        ax.set_xlabel("env steps [M]", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[2].legend(fontsize=8)  # env steps/s: logged from the first iteration
    fig.suptitle(f"learning per env step, {budget:,} env steps per run (curves: 5-iteration running mean)",
                 fontsize=10)
    fig.tight_layout()
    png = out / "learning.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)

    def tail(ms: list[dict], key: str, k: int = 20) -> float:
        y = [m[key] for m in ms if isinstance(m.get(key), (int, float)) and math.isfinite(m[key])][-k:]
        return sum(y) / len(y) if y else float("nan")

    md = [f"# Learning comparison ({budget:,} env steps per run)", "", "![curves](learning.png)", "",
          "| run | command | iterations | env steps | reward (last 20 it.) | episode length (last 20 it.) | "
          "median env steps/s | " + " | ".join(f"level {t} (last 20 it.)" for t in types)
          + "".join(f" | {t} (last 20 it.)" for _, t in losses) + " |",
          "| --- " * (7 + len(types) + len(losses)) + "|"]
    for n, ms in runs.items():
        sps = sorted(m["perf/env_steps_per_s"] for m in ms if "perf/env_steps_per_s" in m)
        med = sps[len(sps) // 2] if sps else float("nan")
        cmd = " ".join(shlex.quote(c) for c in commands.get(n, []))
        md.append(f"| {n} | `{cmd}` | {ms[-1]['iteration'] if ms else 0} | {ms[-1]['env_steps'] if ms else 0:,} | "
                  f"{tail(ms, 'episode/reward'):.2f} | {tail(ms, 'episode/length'):.0f} | {med:.0f} | "
                  + " | ".join(f"{tail(ms, f'terrain/level_{t}'):.2f}" for t in types)
                  + "".join(f" | {tail(ms, k):.4f}" for k, _ in losses) + " |")
    md.append("")
    index = out / "index.md"
    index.write_text("\n".join(md))
    return index


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="comparison dir: one run dir per variant, index.md, learning.png")
    ap.add_argument("--budget", type=int, required=True, help="env steps per run")
    ap.add_argument("--base", default="", help="sparsewalk train arguments shared by every run")
    ap.add_argument("--run", action="append", default=[], help="NAME=ARGS: a variant and its extra arguments")
    ap.add_argument("--plot-only", action="store_true", help="redraw index.md and learning.png only")
    ap.add_argument("--only", action="append", default=[], help="NAME: train only this run (repeatable)")
    a = ap.parse_args(argv)
    if a.budget <= 0:
        raise SystemExit(f"invalid --budget {a.budget}: allowed an integer > 0")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    base, runs = shlex.split(a.base), parse_runs(a.run)
    spec = {"budget": a.budget, "base": base, "runs": runs}
    unknown = sorted(set(a.only) - set(runs))
    if unknown:
        raise SystemExit(f"invalid --only {', '.join(unknown)}: allowed a --run name ({', '.join(runs)})")
    meta = out / "comparison.json"
    if meta.exists() and json.loads(meta.read_text()) != spec:
        raise SystemExit(f"{meta} holds another comparison {json.loads(meta.read_text())}: use another --out")
    meta.write_text(json.dumps(spec, indent=2) + "\n")
    commands = {}
    for name, extra in runs.items():
        if a.plot_only or (a.only and name not in a.only):
            commands[name] = ["sparsewalk", "train", *base, *extra]
        else:
            commands[name] = train(out, name, base, extra, a.budget)
    print(f"wrote {plot(out, list(runs), commands, a.budget)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
