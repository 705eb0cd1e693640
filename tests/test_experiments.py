"""The ablation-suite runner and the report, on a tiny budget (the CI smoke test)."""

import dataclasses
import json

import pytest
import torch


def _tiny_hmap_gt():
    """The ``hmap_gt`` config with 16-unit networks, and an actor-critic of it."""
    from sparsewalk.algo.actor_critic import actor_critic_for
    from sparsewalk.config import get_preset
    from sparsewalk.env.observations import obs_dims

    cfg = get_preset("hmap_gt")
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, actor_hidden=(16,), critic_hidden=(16,)))
    return cfg, actor_critic_for(cfg, *obs_dims(cfg.env))


def test_tiny_suite_runs_skips_done_runs_and_reports(tmp_path, capsys):
    from sparsewalk.cli import main

    out = tmp_path / "suite"
    args = ["experiment", "ablations", "--budget", "96", "--presets", "proposed,hmap_gt", "--out-dir", str(out),
            "--num-envs", "4", "--levels", "0", "--robots", "2", "--tiles", "1", "--variants", "1", "--eval-episode-s", "0.5", "--quiet"]
    assert main(args) == 0
    for p in ("proposed", "hmap_gt"):
        rows = json.loads((out / p / "crossing_report.json").read_text())["results"]
        assert {r["terrain"] for r in rows} == {"stepping_stones_low", "stepping_stones_high", "balance_beams",
                                                "stepping_beams", "gaps"}
        assert all(r["env_steps"] == 96 and "command" in r for r in rows)
    assert "mae_cm" in json.loads((out / "proposed" / "crossing_report.json").read_text())["results"][0]
    stamp = (out / "proposed" / "crossing_report.json").stat().st_mtime
    assert main(args) == 0  # everything done: skipped
    assert (out / "proposed" / "crossing_report.json").stat().st_mtime == stamp
    capsys.readouterr()
    assert main([*args[:3], "200", *args[4:]]) == 2  # other settings on the same suite dir
    assert "other settings" in capsys.readouterr().err

    rep = tmp_path / "report"
    assert main(["report", str(out / "proposed"), str(out / "hmap_gt"), "--out", str(rep), "--view-moments", "2",
                 "--view-every-s", "0.2", "--video-s", "0.4"]) == 0
    text = (rep / "index.md").read_text()
    for needle in ("## Provenance", "crossing.png", "## Edge violations", "## Reconstruction MAE", "rewards.png",
                   "sparsewalk experiment ablations --budget 96", "recon_views.png", "## Videos"):
        assert needle in text
    for f in ("crossing.png", "rewards.png", "recon_views.png"):
        assert (rep / f).stat().st_size > 1000, f
    from PIL import Image

    for t in ("stepping_stones_low", "balance_beams", "stepping_beams", "gaps"):
        gif = rep / f"video_{t}.gif"
        if gif.exists():  # a robot that falls at once gets a line instead of a clip
            assert Image.open(gif).n_frames >= 2
        else:
            assert f"**{t}**: no video" in text
    capsys.readouterr()
    assert main(["report", str(out / "proposed"), "--out", str(rep), "--video-s", "0"]) == 2
    assert "--video-s" in capsys.readouterr().err


@pytest.mark.parametrize("make, needle", [
    (lambda d: None, "not a training run"),
    (lambda d: ((d / "config.json").write_text("{}"), (d / "metrics.jsonl").write_text("")), "no eval results yet"),
])
def test_report_refuses_dirs_that_are_not_evaluated_runs(tmp_path, capsys, make, needle):
    from sparsewalk.cli import main

    d = tmp_path / "run"
    d.mkdir()
    make(d)
    assert main(["report", str(d), "--out", str(tmp_path / "r")]) == 2
    assert needle in capsys.readouterr().err


def test_unknown_presets_in_the_suite_are_refused(tmp_path, capsys):
    from sparsewalk.cli import main

    assert main(["experiment", "ablations", "--budget", "10", "--presets", "proposed,walker",
                 "--out-dir", str(tmp_path)]) == 2
    assert "walker" in capsys.readouterr().err


def test_tiny_recipe_comparison_runs_resumes_and_writes_its_figures(tmp_path, capsys):
    from sparsewalk.cli import main

    out = tmp_path / "recipes"
    # 4 envs x 24 steps = 96 env steps an iteration: a budget of 288 is 3 iterations, 1 of them soft
    args = ["experiment", "recipes", "--budget", "288", "--out-dir", str(out), "--num-envs", "4", "--levels", "0",
            "--robots", "2", "--tiles", "1", "--soft-fraction", "0.4", "--eval-episode-s", "0.5", "--quiet"]
    assert main(args) == 0
    soft = json.loads((out / "soft" / "config.json").read_text())
    assert soft["env"]["soft_terrain_iterations"] == 1 and soft["train"]["max_iterations"] == 3
    prog = json.loads((out / "progressive" / "config.json").read_text())
    assert prog["env"]["soft_terrain_iterations"] == 0 and prog["env"]["terrain"] == "mixed"
    assert prog["env"]["curriculum"]["adaptive_types"] == 0.0
    adaptive = json.loads((out / "adaptive" / "config.json").read_text())
    assert adaptive["env"]["curriculum"]["adaptive_types"] == 0.75 and adaptive["env"]["soft_terrain_iterations"] == 0
    for r in ("progressive", "soft", "adaptive"):
        rows = json.loads((out / r / "crossing_report.json").read_text())["results"]
        assert len(rows) == 5 and all(x["env_steps"] == 288 for x in rows)
        assert (out / r / "crossing_report_matrix.png").stat().st_size > 1000
    text = (out / "index.md").read_text()
    assert "levels.png" in text and "## soft" in text and "--budget 288" in text
    assert (out / "levels.png").stat().st_size > 1000
    assert "(soft_matrix.png)" in text and (out / "soft_matrix.png").stat().st_size > 1000  # the folder stands alone
    assert "(adaptive_draws.png)" in text and (out / "adaptive_draws.png").stat().st_size > 1000
    assert not (out / "progressive_draws.png").exists()  # only a recipe with adaptive draws has them
    stamp = (out / "soft" / "crossing_report.json").stat().st_mtime
    assert main(args) == 0  # done runs are skipped
    assert (out / "soft" / "crossing_report.json").stat().st_mtime == stamp
    capsys.readouterr()
    assert main([*args, "--recipes", "nope"]) == 2 and "allowed a comma-separated subset" in capsys.readouterr().err
    assert main([*args[:3], "96", *args[4:]]) == 2  # 1 iteration leaves no room for a soft stage
    assert "soft-fraction" in capsys.readouterr().err


def test_tiny_referee_trains_both_ppos_evaluates_and_plots(tmp_path, capsys):
    pytest.importorskip("rsl_rl")
    from sparsewalk.cli import main

    out = tmp_path / "referee"
    # 8 envs x 24 steps = 192 env steps an iteration: a budget of 384 is 2 iterations of each PPO
    args = ["experiment", "referee", "--budget", "384", "--out-dir", str(out), "--num-envs", "8",
            "--episodes", "4", "--eval-episode-s", "0.5", "--seed", "3", "--quiet"]
    assert main(args) == 0
    for algo in ("sparsewalk", "rsl_rl"):
        cfg = json.loads((out / algo / "config.json").read_text())
        assert cfg["train"]["seed"] == 3 and cfg["train"]["max_iterations"] == 2 and cfg["env"]["num_envs"] == 8
        rep = json.loads((out / algo / "eval_report.json").read_text())
        assert rep["env_steps"] == 384 and rep["episodes"] == 4 and rep["algo"] == algo
        assert 0.0 <= rep["fall_rate"] <= 1.0 and rep["vx_err"] >= 0.0
        steps = [json.loads(x)["env_steps"] for x in (out / algo / "metrics.jsonl").read_text().splitlines()]
        assert steps == [192, 384]
    text = (out / "index.md").read_text()
    assert "referee.png" in text and "rsl-rl-lib PPO" in text and "--budget 384" in text
    assert (out / "referee.png").stat().st_size > 1000
    stamp = (out / "rsl_rl" / "eval_report.json").stat().st_mtime
    assert main(args) == 0  # finished runs are skipped
    assert (out / "rsl_rl" / "eval_report.json").stat().st_mtime == stamp
    capsys.readouterr()
    assert main([*args[:3], "768", *args[4:]]) == 2  # other settings in the same out dir
    assert "other settings" in capsys.readouterr().err
    assert main([*args, "--preset", "hmap_gt"]) == 2
    assert "allowed 'flat_blind'" in capsys.readouterr().err


def test_learning_comparison_script_trains_resumes_and_plots(tmp_path, load_script):
    lc = load_script("learning_comparison")
    out = tmp_path / "cmp"
    base = "--preset flat_blind --env.num-envs 4 --ppo.num-steps 4 --ppo.minibatches 2 --quiet"
    args = ["--out", str(out), "--budget", "32", "--base", base, "--run", "one=--ppo.epochs 1",
            "--run", "two=--ppo.epochs 2"]
    assert lc.main(args) == 0
    for name, epochs in (("one", 1), ("two", 2)):
        cfg = json.loads((out / name / "config.json").read_text())
        assert cfg["ppo"]["epochs"] == epochs and cfg["train"]["max_iterations"] == 2  # 32 / (4 x 4)
        assert [json.loads(x)["env_steps"] for x in (out / name / "metrics.jsonl").read_text().splitlines()] == [16, 32]
    text = (out / "index.md").read_text()
    assert "learning.png" in text and "--ppo.epochs 2" in text and "| one |" in text
    assert (out / "learning.png").stat().st_size > 1000
    stamp = (out / "two" / "policy.pt").stat().st_mtime
    assert lc.main(args) == 0  # finished runs are skipped
    assert (out / "two" / "policy.pt").stat().st_mtime == stamp
    with pytest.raises(SystemExit, match="another comparison"):
        lc.main([*args[:3], "64", *args[4:]])
    with pytest.raises(SystemExit, match="at least two"):
        lc.main(["--out", str(tmp_path / "x"), "--budget", "32", "--run", "a=--ppo.epochs 1"])


def test_the_campaign_preset_is_the_winning_recipe():
    from sparsewalk.config import get_preset
    from sparsewalk.config.presets import CAMPAIGN_ADAPTIVE_TYPES
    from sparsewalk.experiments import RecipeSettings, recipe_config
    from sparsewalk.train.checkpoint import config_diff

    winner = "adaptive" if CAMPAIGN_ADAPTIVE_TYPES > 0 else "progressive"
    recipe = recipe_config(winner, RecipeSettings(budget=10_000_000))
    preset = get_preset("hmap_gt_campaign")
    diffs = sorted(d.split(":")[0] for d in config_diff(recipe, preset))
    assert diffs == ["preset", "train.max_iterations", "train.run_dir"]
    assert preset.env.curriculum.adaptive_types == CAMPAIGN_ADAPTIVE_TYPES
    # the paper's hmap_gt keeps the paper's settings
    assert get_preset("hmap_gt").env.curriculum.adaptive_types == 0.0 and get_preset("hmap_gt").ppo.epochs == 5


def test_compare_sweeps_script_summarises_each_sweep_and_warns_on_other_tiles(tmp_path, load_script, capsys):
    cs = load_script("compare_sweeps")
    from sparsewalk.config import SWEEP_TYPES as types

    def sweep(name, seed, low):
        rows = [{"terrain": t, "level": lv, "seed": seed, "robots": 20, "tiles": 2, "mae_cm": 5.0 + lv,
                 "success_rate": low if (t, lv) == ("balance_beams", 0) else 1.0 if lv < 9 else 0.5}
                for t in types for lv in range(10)]
        (tmp_path / name).write_text(json.dumps({"results": rows}))
        return str(tmp_path / name)

    a, b = sweep("a.json", 1, 0.25), sweep("b.json", 1, 0.75)
    assert cs.main([f"old={a}", f"new={b}", "--cells", "balance_beams:0"]) == 0
    out = capsys.readouterr().out
    assert "note:" not in out  # the same tiles
    mean_a = (45 - 1 + 0.25 + 5 * 0.5) / 50
    assert f"| old | {mean_a:.3f} | 0.25 (beams L0) | 0.50 / 0.50 / 0.50 / 0.50 / 0.50 | 10.00 | 14.00 | 0.25 |" in out
    assert "| new |" in out and "0.75 (beams L0)" in out
    assert cs.main([f"old={a}", f"other={sweep('c.json', 2, 0.5)}"]) == 0
    assert "different tiles" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="TYPE:LEVEL"):
        cs.main([f"old={a}", "--cells", "beams:0"])
    with pytest.raises(SystemExit, match="not a sweep report"):
        cs.main([f"x={tmp_path / 'missing.json'}"])


def test_set_config_script_changes_run_time_settings_and_refuses_the_architecture(tmp_path, load_script, capsys):
    """``scripts/set_config.py``: a copy with the named values changed (checked as for training), the weights
    untouched; architecture fields, unknown keys and bad values are refused with what is allowed."""
    from sparsewalk.train import checkpoint as ckpt

    sc = load_script("set_config")
    cfg, pol = _tiny_hmap_gt()
    src, dst = tmp_path / "a.pt", tmp_path / "b.pt"
    ckpt.save(src, {"config": cfg.to_dict(), "iteration": 3, "env_steps": 7, "wall_time": 0.0, "policy": pol.state_dict()})
    assert sc.main([str(src), str(dst), "env.obs.heightmap_floor=-0.42", "env.obs.heightmap_pit_value=-1.0"]) == 0
    new = ckpt.load(dst)
    obs = new["config_obj"].env.obs
    assert (obs.heightmap_floor, obs.heightmap_pit_value) == (-0.42, -1.0) and new["iteration"] == 3
    assert all(torch.equal(v, pol.state_dict()[k]) for k, v in new["policy"].items())
    capsys.readouterr()
    for item, needle in (("ppo.actor_hidden=[8]", "architecture field"), ("env.obs.nope=1", "unknown config key"),
                         ("env.obs.heightmap_pit_value=-0.2", "heightmap_pit_value"), ("env.obs", "dotted.key=value")):
        assert sc.main([str(src), str(tmp_path / "c.pt"), item]) == 2
        assert needle in capsys.readouterr().err
    assert not (tmp_path / "c.pt").exists()


def test_depth_blind_mae_script_is_the_pit_share_times_the_depth_error_and_splits_sweeps_by_depth(tmp_path, load_script, capsys):
    """``scripts/depth_blind_mae.py``: a map exact but for the pits' depth (each reads the middle of Appendix B's
    range) errs by |d - 0.5| on exactly the eval's pit cells; and a sweep's per-tile MAE is split by pit depth."""
    db = load_script("depth_blind_mae")
    flat = db.depth_blind_mae("gaps", 0, tiles=2, step_m=0.5)
    deep = db.depth_blind_mae("balance_beams", 9, tiles=2, step_m=0.5)
    assert 0.0 < flat["pit_share"] < deep["pit_share"] < 1.0  # a level-9 beam is mostly pit, level-0 gaps not
    for r in (flat, deep):
        assert r["guess_m"] == pytest.approx(0.5)
        # every pit cell errs by at most 0.2 m (depths 0.3-0.7), and the expectation is share x 0.1 m
        assert 0.0 < r["depth_blind_mae_cm"] <= 20.0 * r["pit_share"] + 1e-6
        assert r["expected_cm"] == pytest.approx(10.0 * r["pit_share"])

    def report(name, maes):  # one cell, tiles with pits 0.35 / 0.5 / 0.65 m deep
        tiles = {str(i): {"robots": 5, "success_rate": 1.0, "pit_depth": d, "mae_cm": m}
                 for i, (d, m) in enumerate(zip((0.35, 0.5, 0.65), maes))}
        (tmp_path / name).write_text(json.dumps({"results": [{"terrain": "gaps", "level": 3, "per_tile": tiles}]}))
        return str(tmp_path / name)

    split = db.mae_by_depth([report("a.json", (4.0, 5.0, 9.0))])
    assert split["gaps"] == {"< 0.4": -2.0, "0.4-0.6": -1.0, "> 0.6": 3.0, "n": 3}
    assert db.main(["--levels", "0", "--tiles", "2", "--sweep", report("b.json", (6.0, 6.0, 6.0)),
                    "--out", str(tmp_path / "o.json")]) == 0
    out = capsys.readouterr().out
    assert "mean over the five types at level 0" in out and "| gaps | 3 | +0.00 | +0.00 | +0.00 |" in out
    assert len(json.loads((tmp_path / "o.json").read_text())["depth_blind"]) == 5
    # the signed error per tile against its depth: a blind map (every pit read at 0.45 m) errs d - 45 cm on pits
    tiles = {str(i): {"pit_depth": d, "mae_cm": 5.0, "bias_pit_cm": 100 * d - 45.0, "bias_foothold_cm": -1.0}
             for i, d in enumerate((0.32, 0.4, 0.55, 0.68))}
    (tmp_path / "c.json").write_text(json.dumps({"results": [{"terrain": "gaps", "level": 3, "per_tile": tiles}]}))
    fit = db.bias_vs_depth([str(tmp_path / "c.json"), report("d.json", (1.0, 2.0, 3.0))])["gaps"]
    assert fit["tiles"] == 4 and fit["pit_slope"] == pytest.approx(1.0) and fit["pit_bias_at_50cm"] == pytest.approx(5.0)
    assert fit["foothold_slope"] == pytest.approx(0.0, abs=1e-9) and fit["foothold_bias_at_50cm"] == pytest.approx(-1.0)


def test_fall_causes_script_names_each_falls_tile_and_refuses_the_gt_map_without_a_reconstructor(tmp_path, load_script, capsys):
    """``scripts/fall_causes.py``: each fall carries the tile it happened on; ``--gt-map`` is refused, with the
    reason, for a policy that has no reconstructor to replace."""
    from sparsewalk.train import checkpoint as ckpt

    fc = load_script("fall_causes")
    torch.manual_seed(0)
    cfg, pol = _tiny_hmap_gt()
    with torch.no_grad():  # large random actions: the robots fall within the first seconds
        for p in pol.parameters():
            p.mul_(40.0)
    src = tmp_path / "p.pt"
    ckpt.save(src, {"config": cfg.to_dict(), "iteration": 1, "env_steps": 1, "wall_time": 0.0, "policy": pol.state_dict()})
    falls, n = fc.fall_table(str(src), "gaps", 0, robots=4, tiles=2, seed=1)
    assert n == 4 and 1 <= len(falls) <= 4
    for f in falls:
        assert f["tile"] in (0, 1) and f["causes"] and f["step"] >= 1
    with pytest.raises(ValueError, match="terrain reconstructor"):
        fc.fall_table(str(src), "gaps", 0, robots=2, tiles=1, seed=1, gt_map=True)
