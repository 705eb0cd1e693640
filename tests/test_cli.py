"""The command line: help, bad input, and smoke runs of train, eval, play and bench on tiny sizes."""

import json
import os
import subprocess
import sys

import pytest
import torch

from sparsewalk.cli import main

TINY = ["--env.num-envs", "4", "--ppo.num-steps", "4", "--ppo.minibatches", "2", "--ppo.epochs", "1",
        "--ppo.actor-hidden", "16", "16", "--ppo.critic-hidden", "16", "16", "--sim.nthread", "1"]


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("cmd", ["train", "eval", "play", "bench env"])
def test_every_subcommand_documents_its_options(cmd):
    p = subprocess.run([sys.executable, "-m", "sparsewalk", *cmd.split(), "--help"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "--" in p.stdout and "default" in p.stdout


def test_unknown_preset_names_the_allowed_ones(capsys):
    code, _, err = run(["train", "--preset", "nope"], capsys)
    assert code == 2 and "unknown preset 'nope'" in err and "flat_blind" in err


def test_unknown_command(capsys):
    code, _, err = run(["fly"], capsys)
    assert code == 2 and "unknown command 'fly'" in err and "train" in err


@pytest.mark.parametrize("flag,value,needle", [
    ("--env.num-envs", "0", "num_envs=0"),
    ("--sim.dt", "-0.01", "dt=-0.01"),
    ("--ppo.gamma", "1.5", "gamma=1.5"),
])
def test_invalid_config_values_fail_with_the_field_and_range(flag, value, needle):
    p = subprocess.run([sys.executable, "-m", "sparsewalk", "train", flag, value], capture_output=True, text=True)
    assert p.returncode != 0
    text = p.stdout + p.stderr
    assert needle in text and "allowed" in text


def test_missing_and_corrupt_checkpoints(tmp_path, capsys):
    code, _, err = run(["eval", "--checkpoint", str(tmp_path / "nope.pt")], capsys)
    assert code == 2 and "checkpoint not found" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    code, _, err = run(["eval", "--checkpoint", str(bad)], capsys)
    assert code == 2 and "corrupt" in err
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": 1}, foreign)
    code, _, err = run(["eval", "--checkpoint", str(foreign)], capsys)
    assert code == 2 and "not a sparsewalk checkpoint" in err


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    assert main(["train", "--quiet", "--train.run-dir", str(run_dir), "--train.max-iterations", "2", *TINY]) == 0
    return run_dir


def test_train_then_resume_continues_the_iteration_count(tiny_run, capsys):
    code, out, _ = run(["train", "--quiet", "--resume", "--train.run-dir", str(tiny_run),
                        "--train.max-iterations", "3", *TINY], capsys)
    assert code == 0 and "iterations=3" in out
    assert len((tiny_run / "metrics.jsonl").read_text().splitlines()) == 3


def test_a_copied_run_dir_resumes_where_it_is_now(tiny_run, tmp_path, capsys):
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(tiny_run, moved)  # a run dir copied elsewhere (a campaign continues from a comparison's run)
    n = len((moved / "metrics.jsonl").read_text().splitlines())
    code, out, _ = run(["train", "--quiet", "--resume", "--train.run-dir", str(moved),
                        "--train.max-iterations", str(n + 1), *TINY], capsys)
    assert code == 0 and f"iterations={n + 1}" in out
    assert len((moved / "metrics.jsonl").read_text().splitlines()) == n + 1
    assert len((tiny_run / "metrics.jsonl").read_text().splitlines()) == n  # the original is left alone


def test_resume_with_a_different_config_is_refused(tiny_run, capsys):
    args = [a if a != "16" else "32" for a in TINY]
    code, _, err = run(["train", "--quiet", "--resume", "--train.run-dir", str(tiny_run), *args], capsys)
    assert code == 2 and "ppo.actor_hidden" in err and "differs" in err


def test_resume_with_named_setting_changes(tiny_run, tmp_path, capsys):
    import shutil

    rd = tmp_path / "changed"
    shutil.copytree(tiny_run, rd)
    n = len((rd / "metrics.jsonl").read_text().splitlines())
    base = ["train", "--quiet", "--resume", "--train.run-dir", str(rd), *TINY]
    change = ["--env.curriculum.revisit", "0.2", "--ppo.entropy-coef", "0.005"]
    code, _, err = run([*base, *change, "--train.max-iterations", str(n + 1)], capsys)
    assert code == 2 and "env.curriculum.revisit" in err and "--train.resume-changes" in err  # not named: refused
    code, out, err = run([*base, *change, "--train.max-iterations", str(n + 1), "--train.resume-changes",
                          "env.curriculum", "ppo.entropy_coef"], capsys)
    assert code == 0 and f"iterations={n + 1}" in out
    assert "env.curriculum.revisit: 0.0 -> 0.2" in err and "ppo.entropy_coef: 0.01 -> 0.005" in err
    log = [json.loads(line) for line in (rd / "config_changes.jsonl").read_text().splitlines()]
    assert log[-1]["iteration"] == n and len(log[-1]["changes"]) == 2
    # the new checkpoint holds the new settings: a later resume with them needs no flag
    code, out, _ = run([*base, *change, "--train.max-iterations", str(n + 2)], capsys)
    assert code == 0 and f"iterations={n + 2}" in out
    # the thread counts (two runs sharing a host) and the kept policy copies may always change: no flag, nothing
    # logged as a change
    code, out, _ = run([*base, *change, "--sim.nthread", "2", "--train.torch-threads", "1",
                        "--train.keep-policies", "25", "--train.max-iterations", str(n + 3)], capsys)
    assert code == 0 and f"iterations={n + 3}" in out
    assert len((rd / "config_changes.jsonl").read_text().splitlines()) == len(log)
    from sparsewalk.config.schema import resume_changeable

    assert resume_changeable("train.teacher_mix") and resume_changeable("train.teacher_mix_iterations")  # DAgger's mix
    assert resume_changeable("train.teacher") and not resume_changeable("train.teacher_x")  # a new labeller
    # settings that a saved state or a tensor shape depends on can't be named
    with pytest.raises(SystemExit):  # refused while parsing the flags
        main([*base, "--train.resume-changes", "ppo.actor_hidden"])
    err = capsys.readouterr().err
    assert "resume_changes='ppo.actor_hidden'" in err and "allowed" in err and "env.curriculum" in err


def test_resume_onto_more_tiles_per_level_restarts_the_episodes_and_keeps_the_curriculum(tmp_path, capsys):
    from sparsewalk.train import checkpoint as ckpt

    rd = tmp_path / "gaps"
    base = ["train", "--quiet", "--train.run-dir", str(rd), *TINY, "--env.terrain", "gaps"]
    assert main([*base, "--env.curriculum.variants", "1", "--train.max-iterations", "2"]) == 0
    capsys.readouterr()
    # the pool size is a saved-state dependency, so it needs naming like any other change
    code, _, err = run([*base, "--resume", "--env.curriculum.variants", "3", "--train.max-iterations", "3"], capsys)
    assert code == 2 and "env.curriculum.variants" in err
    code, out, err = run([*base, "--resume", "--env.curriculum.variants", "3", "--train.max-iterations", "3",
                          "--train.resume-changes", "env.curriculum.variants"], capsys)
    assert code == 0 and "iterations=3" in out
    assert "env.curriculum.variants: 1 -> 3" in err and "every episode restarts on the new tiles" in err
    after = ckpt.load(rd / "checkpoint.pt")
    assert after["config"]["env"]["curriculum"]["variants"] == 3
    assert int(after["ranks"][0]["env"]["pool_size"]) == 3 * 10  # (the curriculum's carry-over: test_terrain_env)


def test_resume_falls_back_to_the_previous_checkpoint_when_the_last_is_truncated(tmp_path, capsys):
    run_dir = tmp_path / "run"
    base = ["train", "--quiet", "--train.run-dir", str(run_dir), "--train.save-interval", "1", *TINY]
    assert main([*base, "--train.max-iterations", "2"]) == 0
    capsys.readouterr()
    last = run_dir / "checkpoint.pt"
    assert (run_dir / "checkpoint.prev.pt").is_file()
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 3])  # a checkpoint cut short
    code, out, err = run([*base, "--resume", "--train.max-iterations", "3"], capsys)
    assert code == 0 and "falling back to the previous checkpoint" in err and "(iteration 1)" in err
    assert "iterations=3" in out


def test_a_diverged_update_stops_with_the_iteration_and_loss_and_keeps_the_last_checkpoint(tmp_path, capsys,
                                                                                          monkeypatch):
    from sparsewalk.train.trainer import Trainer

    run_dir = tmp_path / "run"
    base = ["train", "--quiet", "--train.run-dir", str(run_dir), "--train.save-interval", "1", *TINY]
    assert main([*base, "--train.max-iterations", "1"]) == 0
    before = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    real = Trainer.update

    def nan_update(self):
        return real(self) | {"loss/value": float("nan")}

    monkeypatch.setattr(Trainer, "update", nan_update)
    capsys.readouterr()
    code, _, err = run([*base, "--resume", "--train.max-iterations", "3"], capsys)
    assert code == 1 and "iteration 2" in err and "loss/value=nan" in err and "last good checkpoint" in err
    after = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert after["iteration"] == before["iteration"] == 1


def test_checkpoint_of_another_preset_or_architecture_is_refused(tiny_run, tmp_path, capsys):
    code, _, err = run(["eval", "--checkpoint", str(tiny_run / "policy.pt"), "--preset", "nope"], capsys)
    assert code == 2 and "unknown preset" in err
    # A checkpoint whose weights do not fit the architecture its config describes.
    payload = torch.load(tiny_run / "policy.pt", weights_only=False)
    payload["config"]["ppo"]["actor_hidden"] = [64, 64]
    torch.save(payload, tmp_path / "mismatch.pt")
    code, _, err = run(["eval", "--checkpoint", str(tmp_path / "mismatch.pt")], capsys)
    assert code == 2 and "does not match" in err and "flat_blind" in err


def test_eval_writes_reports_and_ends_with_the_metrics_line(tiny_run, tmp_path, capsys):
    code, out, _ = run(["eval", "--quiet", "--checkpoint", str(tiny_run / "policy.pt"), "--episodes", "4",
                        "--out", str(tmp_path / "rep")], capsys)
    assert code == 0
    last = out.strip().splitlines()[-1]
    assert last.startswith("vx_err=") and " yaw_err=" in last and " fall_rate=" in last
    data = json.loads((tmp_path / "rep.json").read_text())
    assert data["episodes"] == 4 and 0.0 <= data["fall_rate"] <= 1.0
    assert f"vx_err={data['vx_err']:.4f}" in last
    assert "| fall rate |" in (tmp_path / "rep.md").read_text()


def test_play_renders_a_video_offscreen(tiny_run, tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "clip.gif"
    code, _, _ = run(["play", "--checkpoint", str(tiny_run / "policy.pt"), "--out", str(out), "--seconds", "0.4",
                      "--width", "96", "--height", "64", "--fps", "10"], capsys)
    assert code == 0
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 4 and frames.shape[1:3] == (64, 96)
    assert frames.std() > 5  # not a blank image


def test_bench_env_prints_the_figures_line(capsys):
    code, out, _ = run(["bench", "env", "--num-envs", "8", "--steps", "5", "--repeats", "1", "--threads", "1"],
                       capsys)
    assert code == 0
    last = out.strip().splitlines()[-1]
    fields = dict(kv.split("=") for kv in last.split())
    assert set(fields) == {"env_steps_per_s", "physics_steps_per_s", "ratio"}
    assert float(fields["env_steps_per_s"]) > 0 and float(fields["ratio"]) > 0


def test_bench_train_prints_each_iteration_as_it_ends_then_the_figures_line(capsys):
    code, out, _ = run(["bench", "train", "--preset", "flat_blind", "--num-envs", "4", "--iterations", "2",
                        "--threads", "1"], capsys)
    assert code == 0
    lines = out.strip().splitlines()
    per_iteration = [ln for ln in lines if ln.startswith("iteration ") and "/3" in ln]
    assert [ln.split(":")[0] for ln in per_iteration] == ["iteration 1/3 (warm-up)", "iteration 2/3", "iteration 3/3"]
    assert all("env steps/s" in ln and "mean step reward" in ln for ln in per_iteration)
    rewards = lines[-2].split(":")[1].split()
    assert len(rewards) == 3  # the warm-up's and the two timed iterations'
    assert lines[-3].startswith("env alone (same config") and "training runs at" in lines[-3]
    key, value = lines[-1].split("=")
    assert key == "train_env_steps_per_s" and float(value) > 0


def test_bench_train_refuses_options_its_preset_cannot_run(capsys, tmp_path):
    code, _, err = run(["bench", "train", "--preset", "flat_blind", "--num-envs", "4", "--teacher", "t.pt"], capsys)
    assert code == 2 and "allowed with preset 'proposed'" in err
    code, _, err = run(["bench", "train", "--preset", "proposed", "--num-envs", "4", "--teacher",
                        str(tmp_path / "none.pt")], capsys)
    assert code == 2 and "no such file" in err and "none.pt" in err
    code, _, err = run(["bench", "train", "--preset", "flat_blind", "--num-envs", "4", "--map-encoder", "8"], capsys)
    assert code == 2 and "allowed with preset 'hmap_gt'" in err


def test_capped_openmp_threads_make_idle_workers_sleep_unless_the_user_chose(monkeypatch):
    from sparsewalk.cli import main

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    assert main(["--help"]) == 0
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    main(["--help"])
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
    monkeypatch.delenv("OMP_NUM_THREADS")
    monkeypatch.delenv("OMP_WAIT_POLICY")
    main(["--help"])
    assert "OMP_WAIT_POLICY" not in os.environ


def test_a_thread_count_on_the_command_line_also_bounds_and_quiets_openmp(monkeypatch):
    """``--threads N`` / ``--train.torch-threads N`` set OMP_NUM_THREADS (and so PASSIVE waits) when it is unset,
    before torch loads; a variable the user set, a zero (every core) and a flag without a count are left alone."""
    from sparsewalk.cli import share_cores_quietly

    for argv in (["pretrain", "--threads", "1"], ["train", "--train.torch-threads=1", "--preset", "hmap_gt"]):
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
        share_cores_quietly(argv)
        assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    share_cores_quietly(["pretrain", "--threads", "1"])
    assert os.environ["OMP_NUM_THREADS"] == "2"
    for argv in (["pretrain", "--threads", "0"], ["pretrain", "--threads"]):
        monkeypatch.delenv("OMP_NUM_THREADS")
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
        share_cores_quietly(argv)
        assert "OMP_NUM_THREADS" not in os.environ and "OMP_WAIT_POLICY" not in os.environ
        monkeypatch.setenv("OMP_NUM_THREADS", "2")


def test_the_default_torch_threads_follow_omp_num_threads(monkeypatch):
    from sparsewalk.train.trainer import set_threads

    before = torch.get_num_threads()
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        set_threads(0)
        assert torch.get_num_threads() == 1
        set_threads(2)
        assert torch.get_num_threads() == 2  # an explicit count wins
        monkeypatch.setenv("OMP_NUM_THREADS", "junk")
        set_threads(0)
        assert torch.get_num_threads() >= 1
    finally:
        torch.set_num_threads(before)


def test_training_keeps_its_thread_count_when_another_library_changes_it(monkeypatch, tiny_cfg):
    """numba's first kernels start the OpenMP pool that torch shares at numba's count: the trainer sets its own
    again before collecting and before updating (else a resumed run would sum in another order)."""
    from sparsewalk.train.trainer import make_trainer

    before = torch.get_num_threads()
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        t = make_trainer(tiny_cfg, quiet=True)
        assert t.threads == 1
        torch.set_num_threads(2)  # what the numba pool's start does
        seen = []
        collect, update = t.collect, t.update
        t.collect = lambda: (seen.append(torch.get_num_threads()), collect())[1]
        t.update = lambda: (seen.append(torch.get_num_threads()), torch.set_num_threads(2), update())[2]
        t.train_iteration()
        t.env.close()
        assert seen == [1, 1]
    finally:
        torch.set_num_threads(before)


def test_resume_onto_continuous_training_beams_builds_the_tiles_anew(tmp_path, capsys):
    from sparsewalk.train import checkpoint as ckpt

    rd = tmp_path / "beams"
    base = ["train", "--quiet", "--train.run-dir", str(rd), *TINY, "--env.terrain", "balance_beams"]
    assert main([*base, "--train.max-iterations", "2"]) == 0
    capsys.readouterr()
    new = ["--env.terrain-cfg.beam-continuous-share", "1", "--env.terrain-cfg.beam-continuous-width", "0.45", "0.15"]
    code, _, err = run([*base, "--resume", *new, "--train.max-iterations", "3"], capsys)
    assert code == 2 and "env.terrain_cfg.beam_continuous_share" in err
    # Appendix B's own tile settings stay fixed on resume
    with pytest.raises(SystemExit):
        main([*base, "--resume", "--env.terrain-cfg.beam-width", "0.5", "0.2", "--train.max-iterations", "3",
              "--train.resume-changes", "env.terrain_cfg.beam_width"])
    assert "env.terrain_cfg.beam_width" in capsys.readouterr().err
    code, out, err = run([*base, "--resume", *new, "--train.max-iterations", "3", "--train.resume-changes",
                          "env.terrain_cfg.beam_continuous_share", "env.terrain_cfg.beam_continuous_width"], capsys)
    assert code == 0 and "iterations=3" in out
    assert "beam_continuous_share: 0.0 -> 1.0" in err and "pool changed (its tiles' settings)" in err
    after = ckpt.load(rd / "checkpoint.pt")
    assert list(after["config"]["env"]["terrain_cfg"]["beam_continuous_width"]) == [0.45, 0.15]
