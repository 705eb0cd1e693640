"""The paper's experiments as commands: the ablation suite runner and the Markdown report.

Suite layout (``--out-dir``, default ``experiments/ablations``):
    suite.json            the suite's settings; a resumed suite must use the same ones
    <preset>/             a training run dir (config.json, metrics.jsonl, checkpoint.pt, policy.pt)
    <preset>/crossing_report.{json,md}   the crossing eval of its final policy (written last: a run with
                                          it is done and skipped on a rerun)
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from pathlib import Path

from tqdm import tqdm

from sparsewalk.config import SWEEP_TYPES, ConfigError, get_preset
from sparsewalk.config.presets import CAMPAIGN_ADAPTIVE_TYPES, campaign_teacher_settings

SUITE = ("proposed", "hmap_gt", "no_adasmpl", "no_ftedge", "no_terprog", "no_trcr", "no_prop", "no_gru",
         "no_refine", "no_hf")
"""The paper's proposed method and its nine comparisons (Sec. III-B, Appendix C)."""
SPARSE = SWEEP_TYPES
PAPER_ROBOTS, PAPER_TILES = 500, 10


def budget_iterations(budget: int, num_envs: int, cfg) -> int:
    """PPO iterations that reach ``budget`` env steps (rounded up to a whole iteration)."""
    return max(1, math.ceil(budget / (num_envs * cfg.ppo.num_steps)))


@dataclasses.dataclass(frozen=True)
class SuiteSettings:
    budget: int
    num_envs: int
    seed: int
    levels: tuple[int, ...]
    robots: int
    tiles: int
    variants: int = 4
    eval_episode_s: float = 20.0

    def iterations(self, cfg) -> int:
        return budget_iterations(self.budget, self.num_envs, cfg)


def run_suite(out_dir: str | Path, settings: SuiteSettings, presets: tuple[str, ...] = SUITE,
              quiet: bool = False) -> list[Path]:
    """Train and evaluate every preset one after another; done runs are skipped, interrupted ones resume."""
    for p in presets:
        get_preset(p)  # unknown names fail here, listing the allowed ones
    configs = {}
    for name in presets:
        base = get_preset(name)
        configs[name] = dataclasses.replace(base, env=dataclasses.replace(
            base.env, num_envs=settings.num_envs,
            curriculum=dataclasses.replace(base.env.curriculum, variants=settings.variants)))
    command = (f"sparsewalk experiment ablations --budget {settings.budget} --num-envs {settings.num_envs} "
               f"--seed {settings.seed}")
    return _train_and_evaluate(Path(out_dir), "suite.json", dataclasses.asdict(settings), configs, settings,
                               "ablation suite", command, quiet)


def _claim_out_dir(out: Path, meta_name: str, wanted: dict) -> None:
    """Create ``out`` and record the experiment's settings in ``out/<meta_name>``; an experiment resumed in the
    same directory must ask for the same settings."""
    out.mkdir(parents=True, exist_ok=True)
    meta = out / meta_name
    wanted = {k: (list(v) if isinstance(v, tuple) else v) for k, v in wanted.items()}
    if meta.exists():
        saved = json.loads(meta.read_text())
        diff = {k: (saved.get(k), v) for k, v in wanted.items() if saved.get(k) != v}
        if diff:
            raise ConfigError(f"{meta} was started with other settings {diff} (saved, requested): use another "
                              "--out-dir or the same settings to resume")
    else:
        meta.write_text(json.dumps(wanted, indent=2) + "\n")


def _train_and_evaluate(out: Path, meta_name: str, wanted: dict, configs: dict, settings, desc: str, command: str,
                        quiet: bool) -> list[Path]:
    """Train every config to the settings' budget under ``out/<name>`` and sweep it; a run with its crossing
    report is done and skipped, one with a checkpoint resumes. ``out/<meta_name>`` keeps the settings, and a
    resumed experiment must use the same ones."""
    from sparsewalk.eval.crossing import evaluate_crossing, write_crossing
    from sparsewalk.eval.matrix import matrix_path, plot_matrix
    from sparsewalk.eval.policy_io import deterministic_actor, load_policy
    from sparsewalk.train.trainer import CHECKPOINT, make_trainer

    _claim_out_dir(out, meta_name, wanted)
    done = []
    bar = tqdm(list(configs), desc=desc, unit="run", disable=quiet)
    for name in bar:
        bar.set_postfix_str(name)
        run = out / name
        report = run / "crossing_report.json"
        if report.exists():
            done.append(run)
            continue
        cfg = configs[name]
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, run_dir=str(run), seed=settings.seed))
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, max_iterations=settings.iterations(cfg)))
        t0 = time.time()
        trainer = make_trainer(cfg, resume=(run / CHECKPOINT).exists(), quiet=quiet)
        trainer.learn()
        trainer.env.close()
        policy, pcfg, _ = load_policy(run / "policy.pt")
        act = deterministic_actor(policy)
        rows = [evaluate_crossing(act, pcfg, t, lv, robots=settings.robots, tiles=settings.tiles,
                                  seed=settings.seed + 1, progress=not quiet, episode_s=settings.eval_episode_s)
                for t in SPARSE for lv in settings.levels]
        for r in rows:
            r["command"] = command
            r["checkpoint"] = str(run / "policy.pt")
            r["env_steps"] = trainer.env_steps
            r["suite_wall_s"] = time.time() - t0
        jp, _ = write_crossing(rows, run / "crossing_report", str(run / "policy.pt"))
        plot_matrix(rows, matrix_path(jp), f"{name}: {run / 'policy.pt'}")
        done.append(run)
    return done


# -- recipes (issue 23): how many env steps a training recipe needs to climb the levels -----------------------
RECIPES = ("progressive", "soft", "adaptive")
"""progressive: the paper's progressive curriculum on the real tiles from the start; soft: the same with soft
terrain (BeamDojo's stage 1) for the first ``soft_fraction`` of the budget, then the real tiles; adaptive: the
progressive curriculum with ``CAMPAIGN_ADAPTIVE_TYPES`` (0.75) of its advanced-type draws weighted by each type's
failure rate (``CurriculumConfig.adaptive_types``; the preset hmap_gt_campaign is this recipe)."""


@dataclasses.dataclass(frozen=True)
class RecipeSettings:
    budget: int
    num_envs: int = 1024
    seed: int = 0
    levels: tuple[int, ...] = tuple(range(10))
    robots: int = 100
    tiles: int = 4
    init_from: str = ""
    soft_fraction: float = 0.5
    variants: int = 4
    eval_episode_s: float = 20.0

    def iterations(self, cfg) -> int:
        return budget_iterations(self.budget, self.num_envs, cfg)


def recipe_base(settings: RecipeSettings, adaptive_types: float = 0.0):
    """The teacher (``hmap_gt``) with the campaign's settings (``campaign_teacher_settings``) at the comparison's
    env count, tile variants and warm start."""
    base = campaign_teacher_settings(get_preset("hmap_gt"), adaptive_types)
    e = base.env
    return dataclasses.replace(
        base,
        env=dataclasses.replace(e, num_envs=settings.num_envs,
                                curriculum=dataclasses.replace(e.curriculum, variants=settings.variants)),
        train=dataclasses.replace(base.train, init_from=settings.init_from))


def recipe_config(name: str, settings: RecipeSettings):
    if name not in RECIPES:
        raise ConfigError(f"unknown recipe {name!r}: allowed {list(RECIPES)}")
    cfg = recipe_base(settings, CAMPAIGN_ADAPTIVE_TYPES if name == "adaptive" else 0.0)
    if name == "soft":
        n = int(settings.soft_fraction * settings.iterations(cfg))
        if not 0 < n < settings.iterations(cfg):
            raise ConfigError(f"invalid --soft-fraction {settings.soft_fraction}: the soft stage must be at least "
                              f"one iteration and end before the budget's {settings.iterations(cfg)} iterations")
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, soft_terrain_iterations=n))
    return cfg


def run_recipes(out_dir: str | Path, settings: RecipeSettings, recipes: tuple[str, ...] = RECIPES,
                quiet: bool = False) -> list[Path]:
    """Train the teacher with every recipe at the same budget, one after another, sweep each, and write the
    comparison (``out_dir/index.md``); done runs are skipped, an interrupted one resumes."""
    configs = {name: recipe_config(name, settings) for name in recipes}
    command = (f"sparsewalk experiment recipes --budget {settings.budget} --num-envs {settings.num_envs} "
               f"--seed {settings.seed} --robots {settings.robots} --tiles {settings.tiles} "
               f"--recipes {','.join(recipes)} --out-dir {out_dir}"
               + (f" --init-from {settings.init_from}" if settings.init_from else "")
               + (f" --soft-fraction {settings.soft_fraction}" if "soft" in recipes else ""))
    done = _train_and_evaluate(Path(out_dir), "recipes.json", dataclasses.asdict(settings), configs, settings,
                               "recipes", command, quiet)
    write_recipe_comparison(done, Path(out_dir), command)
    return done


def write_recipe_comparison(run_dirs: list[Path], out: Path, command: str) -> Path:
    """``out/index.md``: the mean terrain level per type against env steps for every recipe, and each
    recipe's crossing success matrix at the end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sparsewalk.eval.matrix import matrix_markdown, matrix_path, sweep_summary

    runs = [_load_run(Path(p)) for p in run_dirs]
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(SPARSE), figsize=(3.6 * len(SPARSE), 3.2), squeeze=False, sharey=True)
    for ax, t in zip(axes[0], SPARSE):
        for k, r in enumerate(runs):
            ms = [m for m in r["metrics"] if f"terrain/level_{t}" in m]
            ax.plot([m["env_steps"] / 1e6 for m in ms], [m[f"terrain/level_{t}"] for m in ms], color=f"C{k}",
                    label=r["dir"].name)
        ax.set_title(t, fontsize=9)
        ax.set_xlabel("env steps [M]")
    axes[0][0].set_ylabel("mean training level")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "levels.png", dpi=100)
    plt.close(fig)
    md = ["# Training recipes: terrain levels reached per env step", "", f"Command: `{command}`.", "",
          "![mean training level per type](levels.png)", ""]
    for r in runs:  # a recipe with adaptive type draws: its failure rates and draw probabilities
        if _plot_draws(r, out / f"{r['dir'].name}_draws.png"):
            md += [f"![{r['dir'].name}: failure rates and draw probabilities]({r['dir'].name}_draws.png)", ""]
    for r in runs:
        steps = r["metrics"][-1].get("env_steps", 0) if r["metrics"] else 0
        png = matrix_path(r["dir"] / "crossing_report.json")
        if png.exists():  # a copy beside index.md, so that the comparison folder stands alone
            shutil.copyfile(png, out / f"{r['dir'].name}_matrix.png")
        rel = f"{r['dir'].name}_matrix.png"
        md += [f"## {r['dir'].name} ({steps:,} env steps)", "", f"![{r['dir'].name}]({rel})", "",
               matrix_markdown(r["rows"]), ""]
        md += ["| type | lowest success, levels 0-5 | success at level 9 |", "| --- | --- | --- |"]
        for t, v in sweep_summary(r["rows"]).items():
            md.append(f"| {t} | {v.get('min_0_5', float('nan')):.2f} | {v.get('at_9', float('nan')):.2f} |")
        md.append("")
    index = out / "index.md"
    index.write_text("\n".join(md))
    return index


def _plot_draws(run: dict, path: Path) -> bool:
    """The failure rate and draw probability of each advanced type against env steps, for a run with adaptive
    type draws (``terrain/draw_<type>`` in its metrics); False, and nothing written, for any other run."""
    import matplotlib.pyplot as plt

    from sparsewalk.terrain.curriculum import ADVANCED_TYPES

    ms = [m for m in run["metrics"] if f"terrain/draw_{ADVANCED_TYPES[0]}" in m]
    if not ms:
        return False
    x = [m["env_steps"] / 1e6 for m in ms]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for k, t in enumerate(ADVANCED_TYPES):
        axes[0].plot(x, [m.get(f"terrain/fail_{t}", float("nan")) for m in ms], color=f"C{k}", label=t)
        axes[1].plot(x, [m[f"terrain/draw_{t}"] for m in ms], color=f"C{k}", label=t)
    axes[0].set_title("failure rate (share of ended episodes moved down)", fontsize=9)
    axes[1].set_title("draw probability among the advanced types", fontsize=9)
    for ax in axes:
        ax.set_xlabel("env steps [M]")
        ax.set_ylim(0, 1)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


# -- report ------------------------------------------------------------------------------------------
def _load_run(path: Path) -> dict:
    cfg_p, met_p, cr_p = path / "config.json", path / "metrics.jsonl", path / "crossing_report.json"
    if not cfg_p.exists() or not met_p.exists():
        raise ConfigError(f"{path} is not a training run (no config.json / metrics.jsonl): train one with "
                          "`sparsewalk train --train.run-dir DIR` or `sparsewalk experiment ablations`")
    if not cr_p.exists():
        raise ConfigError(f"{path} has no eval results yet: run `sparsewalk eval --checkpoint {path / 'policy.pt'} "
                          f"--terrain all --out {path / 'crossing_report'}` first")
    cfg = json.loads(cfg_p.read_text())
    metrics = [json.loads(line) for line in met_p.read_text().splitlines() if line.strip()]
    rows = json.loads(cr_p.read_text())["results"]
    return {"dir": path, "name": cfg.get("preset", path.name), "config": cfg, "metrics": metrics, "rows": rows}


VIEW_TYPES = ("stepping_stones_low", "balance_beams", "stepping_beams", "gaps")
"""The paper's four sparse terrain types, for the reconstruction views and the videos."""


def _views_section(runs: list[dict], out: Path, views: bool, moments: int, every_s: float, video_s: float,
                   seed: int) -> list[str]:
    from sparsewalk.eval.views import reconstruction_views, terrain_video

    md = ["## Reconstruction views (like Fig. 1-B)", ""]
    recon = [r for r in runs if r["config"].get("model", {}).get("kind") == "paper"
             and r["config"]["model"].get("map_source") == "reconstruction"]
    recon.sort(key=lambda r: r["name"] != "proposed")
    if not views:
        return md + ["Left out (`--no-views`).", ""]
    if not recon:
        return md + ["No run has a terrain reconstructor.", ""]
    r = recon[0]
    ckpt = r["dir"] / "policy.pt"
    level = max(x["level"] for x in r["rows"])
    steps = r["metrics"][-1].get("env_steps", 0) if r["metrics"] else 0
    prov = f"{r['name']}, {ckpt}, {steps:,} env steps, seed {seed}, level {level}, vx 0.8 m/s"
    reconstruction_views(ckpt, out / "recon_views.png", VIEW_TYPES, level=level, moments=moments, every_s=every_s,
                         seed=seed, note=prov)
    cmd = (f"sparsewalk report ... (views of `{ckpt}`: one rollout per type, level {level}, seed {seed}, a moment "
           f"every {every_s:g} s)")
    md += [f"Ground truth H^b, rough and refined reconstruction at {moments} moments of one rollout per terrain type "
           f"({prov}); the robot is at the left edge of each map, facing right. Command: {cmd}.", "",
           "![reconstruction views](recon_views.png)", "", "## Videos", "",
           f"{video_s:g} s per terrain type, level {level}, {prov}; insets: the latest depth frame the policy saw "
           "(top) and its refined map, forward up (below).", ""]
    for t in VIEW_TYPES:
        try:
            terrain_video(ckpt, out / f"video_{t}.gif", t, level=level, seconds=video_s, seed=seed)
            md += [f"**{t}**", "", f"![{t}](video_{t}.gif)", ""]
        except RuntimeError as e:  # the robot fell at once: say so rather than fail the report
            md += [f"**{t}**: no video ({e}).", ""]
    return md


def write_report(run_dirs: list[str | Path], out: str | Path, views: bool = True, view_moments: int = 3,
                 view_every_s: float = 1.0, video_s: float = 4.0, seed: int = 0) -> Path:
    """``out/index.md`` with PNG figures: crossing curves, MEV at the hardest level, reconstruction MAE,
    the feet-heightmap table and reward curves, each with its provenance; with ``views``, also the
    reconstruction views and one GIF per terrain type of the first run with a reconstructor (``proposed``
    if given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    runs = [_load_run(Path(p)) for p in run_dirs]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = ["# sparsewalk experiment report", ""]
    md += ["## Provenance", "", "| run | preset | checkpoint | seed | env steps | eval robots x tiles | command |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in runs:
        last = r["metrics"][-1] if r["metrics"] else {}
        row0 = r["rows"][0]
        md.append(f"| `{r['dir']}` | {r['name']} | `{row0.get('checkpoint', r['dir'] / 'policy.pt')}` | "
                  f"{r['config']['train']['seed']} | {last.get('env_steps', 0):,} | {row0['robots']} x {row0['tiles']} | "
                  f"`{row0.get('command', 'sparsewalk eval')}` |")
    small = [r for r in runs if r["rows"][0]["robots"] < PAPER_ROBOTS or r["rows"][0]["tiles"] < PAPER_TILES]
    short = [r for r in runs if r["rows"][0].get("episode_s", 20.0) < 20.0]
    note = "; ".join(x for x in (
        f"fewer robots/tiles than the paper's {PAPER_ROBOTS} x {PAPER_TILES}" if small else "",
        "episodes shorter than 20 s" if short else "") if x)
    md.append("")

    # crossing curves: success (lines) and traversal (bars) against level, per terrain type
    types = [t for t in SPARSE if any(x["terrain"] == t for r in runs for x in r["rows"])]
    fig, axes = plt.subplots(1, len(types), figsize=(4.2 * len(types), 3.4), squeeze=False)
    width = 0.8 / max(len(runs), 1)
    for ax, t in zip(axes[0], types):
        for k, r in enumerate(runs):
            xs = sorted((x["level"], x) for x in r["rows"] if x["terrain"] == t)
            lv = np.array([a for a, _ in xs])
            ax.bar(lv + (k - (len(runs) - 1) / 2) * width, [x["traversal_rate"] for _, x in xs], width, alpha=0.35,
                   color=f"C{k}")
            ax.plot(lv, [x["success_rate"] for _, x in xs], "o-", color=f"C{k}", label=r["name"])
        ax.set_title(t, fontsize=9)
        ax.set_xlabel("level")
        ax.set_ylim(0, 1.05)
    axes[0][0].set_ylabel("success (lines), traversal (bars)")
    axes[0][-1].legend(fontsize=7)
    if note:
        fig.text(0.5, 0.005, note, ha="center", fontsize=8, color="crimson")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(out / "crossing.png", dpi=100)
    plt.close(fig)
    md += ["## Crossing curves (like Fig. 5)", "", "![crossing](crossing.png)", ""]

    # MEV at the hardest evaluated level
    md += ["## Edge violations at the hardest level evaluated", "", "| run | " + " | ".join(types) + " |",
           "| --- |" + " --- |" * len(types)]
    for r in runs:
        cells = []
        for t in types:
            xs = [x for x in r["rows"] if x["terrain"] == t]
            top = max(xs, key=lambda x: x["level"]) if xs else None
            cells.append(f"{top['mev']:.3f} (L{top['level']})" if top else "—")
        md.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    md.append("")

    # reconstruction MAE per terrain at the hardest level evaluated, mean ± std over its tiles (like Table 2)
    recon = [r for r in runs if any("mae_cm" in x for x in r["rows"])]
    md += ["## Reconstruction MAE [cm] (like Table 2: at the hardest level evaluated, mean ± std over tiles)", ""]
    if recon:
        md += ["| run | " + " | ".join(types) + " |", "| --- |" + " --- |" * len(types)]
        for r in recon:
            cells = []
            for t in types:
                xs = [x for x in r["rows"] if x["terrain"] == t and "mae_cm" in x]
                if not xs:
                    cells.append("—")
                    continue
                top = max(xs, key=lambda x: x["level"])
                v = [p["mae_cm"] for p in top.get("per_tile", {}).values() if "mae_cm" in p]
                cells.append(f"{np.mean(v):.2f} ± {np.std(v):.2f} (L{top['level']}, {len(v)} tiles)" if v
                             else f"{top['mae_cm']:.2f} (L{top['level']})")
            md.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    else:
        md.append("No run has a reconstructor.")
    md.append("")

    # feet heightmap ablation (like Table 4)
    byname = {r["name"]: r for r in runs}
    md += ["## Feet heightmap (like Table 4): success and MEV at the hardest level evaluated", ""]
    pair = [byname[n] for n in ("proposed", "no_hf") if n in byname]
    if len(pair) == 2:
        md += ["| terrain | success proposed | success no_hf | MEV proposed | MEV no_hf |", "| --- | --- | --- | --- | --- |"]
        for t in types:
            tops = [max((x for x in r["rows"] if x["terrain"] == t), key=lambda x: x["level"]) for r in pair]
            md.append(f"| {t} | {tops[0]['success_rate']:.3f} | {tops[1]['success_rate']:.3f} | "
                      f"{tops[0]['mev']:.3f} | {tops[1]['mev']:.3f} |")
    else:
        md.append("Needs both `proposed` and `no_hf` runs.")
    md.append("")

    # reward curves
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.4))
    chosen = [byname[n] for n in ("proposed", "no_adasmpl") if n in byname] or runs
    for k, r in enumerate(chosen):
        ms = [m for m in r["metrics"] if "episode/reward" in m]
        steps = [m["env_steps"] for m in ms]
        a.plot(steps, [m.get("episode/rew_feet_edge", 0.0) for m in ms], color=f"C{k}", label=r["name"])
        b.plot(steps, [m["episode/reward"] for m in ms], color=f"C{k}", label=r["name"])
    a.set_title("r_feetedge per episode", fontsize=9)
    b.set_title("total episode reward", fontsize=9)
    for ax in (a, b):
        ax.set_xlabel("env steps")
    b.legend(fontsize=7)
    budgets = ", ".join(f"{r['name']} {r['metrics'][-1].get('env_steps', 0):,}" for r in chosen if r["metrics"])
    fig.text(0.5, 0.005, f"training budget (env steps): {budgets}", ha="center", fontsize=8, color="crimson")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(out / "rewards.png", dpi=100)
    plt.close(fig)
    md += ["## Reward curves (like Fig. 6)", "", "![rewards](rewards.png)", ""]
    md += _views_section(runs, out, views, view_moments, view_every_s, video_s, seed)
    index = out / "index.md"
    index.write_text("\n".join(md))
    return index


# -- referee (issue 25): our PPO against rsl-rl-lib's on the same preset, seed and budget --------------------
REFEREE_ALGOS = ("sparsewalk", "rsl_rl")


@dataclasses.dataclass(frozen=True)
class RefereeSettings:
    budget: int
    preset: str = "flat_blind"
    num_envs: int = 1024
    seed: int = 0
    episodes: int = 256
    """Flat-ground eval episodes (``sparsewalk eval``'s velocity tracking) of each final policy."""
    eval_episode_s: float = 20.0

    def iterations(self, cfg) -> int:
        return budget_iterations(self.budget, self.num_envs, cfg)


def referee_config(settings: RefereeSettings):
    base = get_preset(settings.preset)
    if base.env.policy_heightmaps or base.model.kind == "paper":
        raise ConfigError(f"invalid referee preset {settings.preset!r}: the referee trains a blind MLP policy on "
                          "flat ground with both PPOs and evaluates it with the flat-ground eval; allowed "
                          "'flat_blind'")
    return dataclasses.replace(base, env=dataclasses.replace(base.env, num_envs=settings.num_envs), train=(
        dataclasses.replace(base.train, seed=settings.seed, max_iterations=settings.iterations(base))))


def run_referee(out_dir: str | Path, settings: RefereeSettings, quiet: bool = False) -> Path:
    """Train the preset once with our PPO and once with rsl_rl's (``out/<algo>``), from the same seed to the same
    budget, evaluate both on flat ground (``out/<algo>/eval_report.{json,md}``) and write ``out/index.md`` with
    the reward curves of both. A run with its eval report is done and skipped; an interrupted one resumes."""
    from sparsewalk.eval.locomotion import evaluate_locomotion
    from sparsewalk.eval.policy_io import deterministic_actor, load_policy
    from sparsewalk.integrations.rsl_rl import check_version, train_rsl_rl
    from sparsewalk.train.trainer import CHECKPOINT, make_trainer

    check_version()  # before any training: the second run needs rsl-rl-lib
    base = referee_config(settings)
    out = Path(out_dir)
    _claim_out_dir(out, "referee.json", dataclasses.asdict(settings))
    command = (f"sparsewalk experiment referee --budget {settings.budget} --preset {settings.preset} "
               f"--num-envs {settings.num_envs} --seed {settings.seed} --episodes {settings.episodes}")
    for algo in tqdm(REFEREE_ALGOS, desc="referee", unit="run", disable=quiet):
        run = out / algo
        report = run / "eval_report.json"
        if report.exists():
            continue
        cfg = dataclasses.replace(base, train=dataclasses.replace(base.train, run_dir=str(run)))
        t0 = time.time()
        if algo == "rsl_rl":
            train_rsl_rl(cfg, resume=run.is_dir() and any(run.glob("model_*.pt")), quiet=quiet)
        else:
            trainer = make_trainer(cfg, resume=(run / CHECKPOINT).exists(), quiet=quiet)
            trainer.learn()
            trainer.env.close()
        train_s = time.time() - t0
        policy, pcfg, payload = load_policy(run / "policy.pt")
        pcfg = dataclasses.replace(pcfg, env=dataclasses.replace(pcfg.env, termination=dataclasses.replace(
            pcfg.env.termination, episode_s=settings.eval_episode_s)))
        rep = evaluate_locomotion(deterministic_actor(policy), pcfg, episodes=settings.episodes,
                                  seed=settings.seed + 1, progress=not quiet, checkpoint=str(run / "policy.pt"),
                                  iteration=payload["iteration"], env_steps=payload["env_steps"])
        (run / "eval_report.md").write_text(rep.markdown())
        data = dataclasses.asdict(rep) | {"command": command, "algo": algo, "train_wall_s": train_s}
        tmp = run / "eval_report.json.tmp"
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        tmp.replace(report)  # written last: the run is done
    return write_referee_comparison(out, command)


def _curve(metrics: list[dict], key: str) -> tuple[list[float], list[float]]:
    pts = [(m["env_steps"], m[key]) for m in metrics if isinstance(m.get(key), (int, float)) and math.isfinite(m[key])]
    return [p[0] for p in pts], [p[1] for p in pts]


def write_referee_comparison(out: Path, command: str) -> Path:
    """``out/index.md`` and ``out/referee.png``: episode reward and length against env steps for both PPOs, and
    both flat-ground evals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {}
    for algo in REFEREE_ALGOS:
        run = out / algo
        met, rep = run / "metrics.jsonl", run / "eval_report.json"
        if not met.exists() or not rep.exists():
            raise ConfigError(f"{run} is not a finished referee run (no metrics.jsonl / eval_report.json): run "
                              f"`sparsewalk experiment referee` with --out-dir {out}")
        runs[algo] = {"metrics": [json.loads(x) for x in met.read_text().splitlines() if x.strip()],
                      "eval": json.loads(rep.read_text())}
    label = {"sparsewalk": "sparsewalk PPO", "rsl_rl": "rsl-rl-lib PPO (OnPolicyRunner)"}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for algo, r in runs.items():
        for ax, key in zip(axes, ("episode/reward", "episode/length")):
            x, y = _curve(r["metrics"], key)
            ax.plot([v / 1e6 for v in x], y, label=label[algo])
    for ax, title in zip(axes, ("mean episode reward", "mean episode length [steps]")):
        ax.set_xlabel("env steps [M]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    png = out / "referee.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)

    def last(r, key, n=10):
        _, y = _curve(r["metrics"], key)
        y = y[-n:]
        return sum(y) / len(y) if y else float("nan")

    lines = ["# Referee: our PPO against rsl-rl-lib's", "",
             f"Command: `{command}`", "",
             "Both runs train the same preset with the same env, seed, network, PPO hyperparameters "
             "(docs/rsl_rl.md maps them) and env-step budget; only the PPO implementation differs. The curves "
             "are the env's own episode logs (the same source for both).", "",
             "![reward and episode length against env steps](referee.png)", "",
             "| PPO | iterations | env steps | train wall [s] | reward (last 10 it.) | episode length (last 10 it.) "
             "| eval vx err [m/s] | eval yaw err [rad/s] | eval fall rate |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for algo, r in runs.items():
        e = r["eval"]
        lines.append(f"| {label[algo]} | {e['iteration']} | {e['env_steps']:,} | {e.get('train_wall_s', 0):.0f} | "
                     f"{last(r, 'episode/reward'):.2f} | {last(r, 'episode/length'):.0f} | {e['vx_err']:.4f} | "
                     f"{e['yaw_err']:.4f} | {e['fall_rate']:.4f} |")
    e0 = runs["sparsewalk"]["eval"]
    lines += ["", f"Eval: `sparsewalk eval` on flat ground, {e0['episodes']} episodes of {e0['episode_s']:.0f} s, "
              f"seed {e0['seed']}, observation noise on, no domain randomisation. Train wall times include "
              "whatever else ran on the host.", ""]
    path = out / "index.md"
    path.write_text("\n".join(lines))
    return path
