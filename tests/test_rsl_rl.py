"""rsl-rl-lib interoperability (sparsewalk.integrations.rsl_rl): the VecEnv wrapper, `train --algo rsl_rl`, the
policy.pt it writes, and the refusals. Tests that need rsl-rl-lib skip without it; the missing-package message
is checked either way (the import is blocked)."""

import dataclasses
import importlib
import importlib.metadata
import json
import subprocess
import sys

import pytest
import torch

from sparsewalk.cli import main
from sparsewalk.config import ConfigError, get_preset
from sparsewalk.integrations import IntegrationUnavailable

MISSING = "rsl_rl integration needs rsl-rl-lib: pip install 'sparsewalk[rsl-rl]'"
MODULE = "sparsewalk.integrations.rsl_rl"


@pytest.fixture
def rsl():
    """The integration module (skips without rsl-rl-lib)."""
    pytest.importorskip("rsl_rl")
    return importlib.import_module(MODULE)


def small(preset: str, n: int = 2, **env):
    """A preset on ``n`` envs; terrain presets on one gaps tile per level."""
    cfg = get_preset(preset)
    e = cfg.env
    if e.terrain != "flat":
        env = {"terrain": "gaps", "curriculum": dataclasses.replace(e.curriculum, variants=1), **env}
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, nthread=1),
                               env=dataclasses.replace(e, num_envs=n, **env))


def test_the_core_does_not_import_rsl_rl():
    code = ("import sys, sparsewalk.cli, sparsewalk.train.trainer, sparsewalk.eval.policy_io, sparsewalk.integrations; "
            "assert 'rsl_rl' not in sys.modules and 'tensordict' not in sys.modules, 'imported'")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_a_missing_rsl_rl_lib_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "rsl_rl", None)  # `import rsl_rl` now fails, installed or not
    monkeypatch.delitem(sys.modules, MODULE, raising=False)
    with pytest.raises(ImportError, match=r"rsl_rl integration needs rsl-rl-lib: pip install 'sparsewalk\[rsl-rl\]'"):
        importlib.import_module(MODULE)
    with pytest.raises(IntegrationUnavailable):
        importlib.import_module(MODULE)
    code = main(["train", "--algo", "rsl_rl", "--train.run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and MISSING in err
    assert not (tmp_path / "run").exists()


def test_versions_outside_the_supported_range_are_refused(rsl, monkeypatch, tiny_cfg, tmp_path, capsys):
    assert rsl.SUPPORTED == ">=6.1,<7"
    for ok in ("6.1.0", "6.4.2", "6.10.0rc1"):
        assert rsl.check_version(ok) == ok
    for bad in ("5.5.2", "6.0.1", "7.0.0", "7.0.0rc1", "garbage"):
        with pytest.raises(IntegrationUnavailable,
                           match=rf"rsl-rl-lib {bad} is installed.*supports rsl-rl-lib >=6\.1,<7"):
            rsl.check_version(bad)
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "5.5.2" if name == "rsl-rl-lib" else real(name))
    with pytest.raises(IntegrationUnavailable, match="rsl-rl-lib 5.5.2 is installed"):  # at wrap time
        rsl.RslRlVecEnv(object())
    cfg = dataclasses.replace(tiny_cfg, train=dataclasses.replace(tiny_cfg.train, run_dir=str(tmp_path / "run")))
    with pytest.raises(IntegrationUnavailable, match="5.5.2"):
        rsl.train_rsl_rl(cfg)
    assert not (tmp_path / "run").exists()
    code = main(["train", "--algo", "rsl_rl", "--train.run-dir", str(tmp_path / "run")])
    assert code == 2 and "rsl-rl-lib 5.5.2 is installed" in capsys.readouterr().err
    monkeypatch.delitem(sys.modules, MODULE)
    with pytest.raises(IntegrationUnavailable, match="5.5.2"):  # at import time
        importlib.import_module(MODULE)


def test_the_paper_preset_is_refused_and_pointed_to_distillation(rsl, tmp_path, capsys):
    cfg = get_preset("proposed")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, run_dir=str(tmp_path / "run")))
    with pytest.raises(ConfigError, match=r"(?s)single-stage losses.*DistillationRunner.*'depth'"):
        rsl.train_rsl_rl(cfg)
    code = main(["train", "--algo", "rsl_rl", "--preset", "proposed", "--train.run-dir", str(tmp_path / "run")])
    assert code == 2 and "DistillationRunner" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_flat_blind_wrapper_shapes_and_interface(rsl, tiny_cfg):
    from rsl_rl.env import VecEnv

    from sparsewalk.env import LocomotionEnv

    env = LocomotionEnv(tiny_cfg)
    vec = rsl.RslRlVecEnv(env)
    assert isinstance(vec, VecEnv)
    assert (vec.num_envs, vec.num_actions, vec.max_episode_length) == (8, 12, env.max_episode_steps)
    assert vec.device == env.device and vec.cfg["preset"] == "flat_blind"
    obs = vec.get_observations()
    assert tuple(obs.batch_size) == (8,) and set(obs.keys()) == {"policy", "critic"}
    assert obs["policy"].shape == (8, 10 * 45) and obs["critic"].shape == (8, 52)
    obs, rew, dones, extras = vec.step(torch.zeros(8, 12))
    assert set(obs.keys()) == {"policy", "critic"} and obs is vec.get_observations()
    assert rew.shape == (8,) and dones.shape == (8,) and dones.dtype == torch.long
    assert extras["time_outs"].shape == (8,) and extras["time_outs"].dtype == torch.bool
    assert vec.episode_length_buf is env.episode_length and bool((env.episode_length == 1).all())
    vec.episode_length_buf = torch.arange(8)  # what rsl_rl's init_at_random_ep_len does
    assert vec.episode_length_buf is env.episode_length and env.episode_length.tolist() == list(range(8))
    with pytest.raises(ConfigError, match="allowed a non-empty subset of"):
        rsl.RslRlVecEnv(env, groups=("depth",))
    env.close()


def test_hmap_gt_and_proposed_observation_groups(rsl):
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.env import LocomotionEnv

    env = LocomotionEnv(small("hmap_gt"))
    obs = rsl.RslRlVecEnv(env).get_observations()
    assert {k: tuple(v.shape) for k, v in obs.items()} == {"policy": (2, 450 + 661), "critic": (2, 52 + 661)}
    env.close()

    env = LocomotionEnv(small("proposed"))  # a DistillationRunner's env: CNN student on depth, hmap_gt teacher
    vec = rsl.RslRlVecEnv(env)
    obs, *_ = vec.step(torch.zeros(2, 12))
    assert {k: tuple(v.shape) for k, v in obs.items()} == {
        "policy": (2, 450), "critic": (2, 52 + 661), "depth": (2, 2, 58, 87), "teacher": (2, 450 + 661)}
    torch.testing.assert_close(obs["teacher"], teacher_input(obs["policy"], obs["critic"]), rtol=0, atol=0)
    assert set(rsl.RslRlVecEnv(env, groups=("policy", "depth")).get_observations().keys()) == {"policy", "depth"}
    env.close()


def test_time_outs_are_flagged_as_time_outs_and_falls_are_not(rsl, tiny_cfg):
    from sparsewalk.env import LocomotionEnv

    e = tiny_cfg.env
    env = LocomotionEnv(dataclasses.replace(
        tiny_cfg, env=dataclasses.replace(e, termination=dataclasses.replace(e.termination, episode_s=0.1))))
    vec = rsl.RslRlVecEnv(env)
    assert vec.max_episode_length == 5
    for _ in range(4):
        _, _, dones, extras = vec.step(torch.zeros(8, 12))
        assert not dones.any() and not extras["time_outs"].any() and extras["log"] == {}
    _, _, dones, extras = vec.step(torch.zeros(8, 12))
    assert dones.tolist() == [1] * 8 and extras["time_outs"].tolist() == [True] * 8
    log = extras["log"]
    assert log["Episode/length"].tolist() == [5.0] * 8 and log["Episode/reward"].shape == (8,)
    assert any(k.startswith("Episode/rew_") for k in log)
    assert vec.pop_episodes()["length"] == 5.0 and vec.pop_episodes() == {}
    env.close()

    env = LocomotionEnv(dataclasses.replace(  # every robot "falls" at once: below the minimum base height
        tiny_cfg, env=dataclasses.replace(e, termination=dataclasses.replace(e.termination, min_base_height=5.0))))
    _, _, dones, extras = rsl.RslRlVecEnv(env).step(torch.zeros(8, 12))
    assert dones.tolist() == [1] * 8 and not extras["time_outs"].any()
    env.close()


TINY = ["--env.num-envs", "16", "--ppo.num-steps", "4", "--ppo.minibatches", "2", "--ppo.epochs", "2",
        "--ppo.actor-hidden", "16", "16", "--ppo.critic-hidden", "16", "16", "--sim.nthread", "1",
        "--env.termination.episode-s", "0.1", "--train.save-interval", "1"]


@pytest.fixture(scope="module")
def rsl_run(tmp_path_factory):
    """A 2-iteration `sparsewalk train --algo rsl_rl` of flat_blind on 16 envs (episodes of 5 steps)."""
    pytest.importorskip("rsl_rl")
    run_dir = tmp_path_factory.mktemp("rsl_run")
    assert main(["train", "--algo", "rsl_rl", "--quiet", "--train.run-dir", str(run_dir),
                 "--train.max-iterations", "2", *TINY]) == 0
    return run_dir


def test_a_run_writes_rsl_rl_checkpoints_logs_and_our_policy(rsl, rsl_run):
    from sparsewalk.config import Config
    from sparsewalk.train import checkpoint as ckpt

    names = {p.name for p in rsl_run.iterdir()}
    assert {"config.json", "rsl_rl_cfg.json", "model_0.pt", "model_1.pt", "policy.pt", "metrics.jsonl"} <= names
    assert any(n.startswith("events.out.tfevents") for n in names)
    cfg = Config.from_dict(json.loads((rsl_run / "config.json").read_text()))
    assert cfg.env.num_envs == 16 and cfg.ppo.actor_hidden == (16, 16)
    assert json.loads((rsl_run / "rsl_rl_cfg.json").read_text()) == rsl.runner_config(cfg)
    rows = [json.loads(line) for line in (rsl_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2] and rows[-1]["env_steps"] == 2 * 4 * 16
    assert rows[-1]["episode/length"] == 5.0 and rows[-1]["loss/entropy"] > 0
    p = ckpt.load(rsl_run / "policy.pt")
    assert (p["iteration"], p["env_steps"], p["algo"], p["rsl_rl_checkpoint"]) == (2, 128, "rsl_rl", "model_1.pt")
    assert p["config"] == cfg.to_dict()


def test_our_policy_acts_exactly_like_rsl_rls_actor(rsl, rsl_run):
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.config import Config
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.eval.policy_io import load_policy

    cfg = Config.from_dict(json.loads((rsl_run / "config.json").read_text()))
    env = LocomotionEnv(cfg, seed=3)
    vec = rsl.RslRlVecEnv(env, groups=("policy", "critic"))
    runner = OnPolicyRunner(vec, rsl.runner_config(cfg), log_dir=None, device="cpu")
    runner.load(str(rsl_run / "model_1.pt"))
    policy, _, _ = load_policy(rsl_run / "policy.pt")
    assert isinstance(policy, ActorCritic)
    actor, critic = runner.get_inference_policy("cpu"), runner.alg.critic
    assert int(actor.obs_normalizer.count[0]) == 2 * 4 * 16  # the normaliser was trained: not the identity
    obs = vec.get_observations()
    g = torch.Generator().manual_seed(0)
    wild = TensorDict({k: 20 * torch.randn(v.shape, generator=g) for k, v in obs.items()}, batch_size=[16])
    with torch.inference_mode():
        for o in (obs, wild):  # env observations, and far-off ones that the normalisers clip
            torch.testing.assert_close(policy.action_mean(o["policy"]), actor(o), rtol=0, atol=0)
            torch.testing.assert_close(policy.value(o["critic"]), critic(o).squeeze(-1), rtol=0, atol=0)
        actor(obs, stochastic_output=True)
        torch.testing.assert_close(policy.log_std.exp().expand(16, 12), actor.output_std, rtol=0, atol=0)
    env.close()


def test_eval_accepts_the_policy_of_an_rsl_rl_run(rsl_run, capsys):
    out = rsl_run / "eval"
    code = main(["eval", "--checkpoint", str(rsl_run / "policy.pt"), "--episodes", "2", "--quiet",
                 "--out", str(out)])
    assert code == 0 and "fall_rate=" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".json").read_text())


def test_resume_continues_through_rsl_rl_and_a_fresh_start_is_refused(rsl, rsl_run, capsys):
    from sparsewalk.config import Config
    from sparsewalk.train import checkpoint as ckpt

    cfg = Config.from_dict(json.loads((rsl_run / "config.json").read_text()))
    with pytest.raises(ConfigError, match="already holds rsl_rl checkpoints"):
        rsl.train_rsl_rl(cfg, quiet=True)
    wider = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, actor_hidden=(32, 32)))
    with pytest.raises(ckpt.CheckpointError, match="ppo.actor_hidden"):
        rsl.train_rsl_rl(wider, resume=True, quiet=True)
    longer = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, max_iterations=3))
    path = rsl.train_rsl_rl(longer, resume=True, quiet=True)
    assert "iterations=3" in capsys.readouterr().out
    assert (rsl_run / "model_2.pt").is_file() and ckpt.load(path)["iteration"] == 3
    assert torch.load(rsl_run / "model_2.pt", weights_only=False)["iter"] == 2
    assert len((rsl_run / "metrics.jsonl").read_text().splitlines()) == 3
