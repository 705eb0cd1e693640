"""Supervised pre-training of T-RCr on recorded teacher rollouts (`sparsewalk pretrain`)."""

import dataclasses
import json

import pytest
import torch

from sparsewalk.config import ConfigError, get_preset


def _tiny_teacher(path, seed: int, tweak) -> None:
    """A tiny hmap_gt MLP policy (seeded, ``tweak(actor)`` applied without gradient) saved as a slim checkpoint."""
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.env.observations import obs_dims
    from sparsewalk.train import checkpoint as ckpt

    t = get_preset("hmap_gt")
    t = dataclasses.replace(t, ppo=dataclasses.replace(t.ppo, actor_hidden=(32,), critic_hidden=(32,)))
    a, c = obs_dims(t.env)
    torch.manual_seed(seed)
    teacher = ActorCritic(a, c, 12, (32,), (32,), 0.5, True)
    with torch.no_grad():
        tweak(teacher.actor)
    ckpt.save(path, {"config": t.to_dict(), "iteration": 0, "env_steps": 0, "wall_time": 0.0,
                     "policy": teacher.state_dict()})


@pytest.fixture
def small(tmp_path):
    """A proposed_campaign student config with small networks, a tiny hmap_gt teacher beside it, and a recording
    of 5 robots (one per sparse type at level 0) over 30 steps."""
    from sparsewalk.train.pretrain import record_teacher_rollouts

    path = tmp_path / "teacher.pt"
    _tiny_teacher(path, 3, lambda actor: actor[-1].weight.mul_(0.01))  # near the default pose: the robots stand
    s = get_preset("proposed_campaign")
    s = dataclasses.replace(s, sim=dataclasses.replace(s.sim, nthread=1),
                            ppo=dataclasses.replace(s.ppo, actor_hidden=(32,), critic_hidden=(32,)))
    rec = record_teacher_rollouts(str(path), s, envs=5, steps=30, tiles=1, levels=(0,), seed=5, progress=False)
    return {"teacher": path, "cfg": s, "rec": rec, "dir": tmp_path}


def test_the_recording_keeps_each_depth_pair_once_and_the_targets_of_every_step(small):
    rec = small["rec"]
    assert rec.history.shape == (30, 5, 450) and rec.hb.shape == (30, 5, 33, 17) and rec.dones.shape == (30, 5)
    assert [t for t, _ in rec.cells] == ["stepping_stones_low", "stepping_stones_high", "balance_beams",
                                         "stepping_beams", "gaps"] and rec.cell.tolist() == [0, 1, 2, 3, 4]
    # the camera runs at 10 Hz against the 50 Hz control: about one new pair in five steps, each stored once
    assert 5 <= len(rec.frames) <= 30 * 5 // 3
    assert rec.frame.min() >= 0 and rec.frame.max() == len(rec.frames) - 1
    changes = (rec.frame[1:] != rec.frame[:-1]).sum().item()
    assert changes + 5 == len(rec.frames)  # every stored pair is some step's, from the first step on
    assert torch.isfinite(rec.hb.float()).all() and rec.hb.float().abs().max() > 0.05  # the pits are in the maps


def test_the_batched_replay_equals_the_reconstructors_step_by_step_forward(small):
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import _replay

    rec = small["rec"]
    rec.dones[10, 2] = True  # an episode end inside the chunk: both must restart that env's states
    torch.manual_seed(0)
    pol = PaperPolicy.from_config(small["cfg"])
    envs = torch.tensor([0, 2, 4])
    with torch.no_grad():
        rough, refined, _, _ = _replay(pol, rec, envs, 0, 20, torch.zeros(3, 128), torch.zeros(3, 128))
        hp, h = torch.zeros(3, 128), torch.zeros(3, 128)
        for t in range(20):
            zp, hp = pol.estimator.encode_prop(pol.prop_norm(rec.history[t, envs].float()), hp)
            r, f, h = pol.trcr(rec.frames[rec.frame[t, envs]].float(), zp, h)
            torch.testing.assert_close(rough[t], r, atol=1e-5, rtol=1e-4)
            torch.testing.assert_close(refined[t], f, atol=1e-5, rtol=1e-4)
            keep = (~rec.dones[t, envs]).float()[:, None]
            hp, h = hp * keep, h * keep


def test_pretraining_fits_the_recording_and_trains_only_the_reconstructor(small):
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import pretrain_reconstructor

    torch.manual_seed(0)
    pol = PaperPolicy.from_config(small["cfg"])
    before = {n: p.detach().clone() for n, p in pol.named_parameters()}
    rows = pretrain_reconstructor(pol, small["rec"], epochs=6, batch_envs=4, chunk=10, lr=3e-3, val_share=0.0,
                                  progress=False)
    assert len(rows) == 6 and "val_mae" not in rows[0]
    assert rows[-1]["train_rough_mse"] < 0.5 * rows[0]["train_rough_mse"]
    for n, p in pol.named_parameters():
        assert torch.equal(p, before[n]) != n.startswith("trcr."), n
    with pytest.raises(ConfigError, match="allowed"):
        pretrain_reconstructor(pol, small["rec"], epochs=0)


def test_pretrain_command_writes_a_policy_that_warm_starts_a_student_and_reuses_its_recording(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.eval.policy_io import load_policy

    d = small["dir"]
    args = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0", "--envs", "10", "--steps", "12",
            "--tiles", "1", "--epochs", "2", "--batch-envs", "2", "--recording", str(d / "rec.pt"),
            "--out", str(d / "p.pt"), "--seed", "5"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "recorded 120 env steps" in out and float(out.strip().splitlines()[-1].split("=")[1]) > 0
    pol, cfg, payload = load_policy(d / "p.pt")
    assert cfg.preset == "proposed_campaign" and payload["pretrain"]["recorded_env_steps"] == 120
    assert payload["pretrain"]["epochs_done"] == 2  # written after every epoch
    info = json.loads((d / "p.json").read_text())
    assert len(info["rows"]) == 2 and info["levels"] == [0]
    # a student of that policy: its T-RCr trained, the rest as written (the teacher's critic and normaliser)
    assert main(args[:-4] + ["--student", str(d / "p.pt"), "--out", str(d / "q.pt"), "--epochs", "1"]) == 0
    assert "recording " + str(d / "rec.pt") in capsys.readouterr().out
    q, _, _ = load_policy(d / "q.pt")
    torch.testing.assert_close(q.critic[0].weight, pol.critic[0].weight)
    assert not torch.equal(q.trcr.rough[0].weight, pol.trcr.rough[0].weight)
    # bad input
    bad = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0", "--envs", "7", "--out", str(d / "r.pt")]
    assert main(bad) == 2
    assert "multiple of the 5" in capsys.readouterr().err
    assert main(["pretrain", "--teacher", str(small["teacher"]), "--preset", "hmap_gt", "--out", str(d / "r.pt")]) == 2
    assert "no terrain reconstructor" in capsys.readouterr().err
    assert main(["pretrain", "--teacher", str(small["teacher"]), "--out", str(d / "r.onnx")]) == 2
    assert "ending in .pt" in capsys.readouterr().err


def test_a_recording_of_chosen_types_splits_its_robots_over_those_cells_only(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.train.pretrain import _read_recording

    d = small["dir"]
    base = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0,2", "--steps", "4", "--tiles", "1",
            "--epochs", "0"]
    assert main(base + ["--types", "balance_beams,gaps", "--envs", "4", "--recording", str(d / "bg.pt")]) == 0
    assert "4 cells" in capsys.readouterr().out
    rec = _read_recording(str(d / "bg.pt"))
    cells = [tuple(c) for c in rec.cells]
    assert sorted(cells) == [("balance_beams", 0), ("balance_beams", 2), ("gaps", 0), ("gaps", 2)]
    assert sorted(rec.cell.tolist()) == [0, 1, 2, 3]  # one robot per cell
    # bad input: a type the sweep has not, an unknown name, and robots that do not split over the cells
    assert main(base + ["--types", "flat", "--envs", "2", "--recording", str(d / "f.pt")]) == 2
    assert "allowed 'all' or comma-separated names of stepping_stones_low" in capsys.readouterr().err
    assert main(base + ["--types", "lava", "--envs", "2", "--recording", str(d / "f.pt")]) == 2
    assert "unknown terrain type 'lava'" in capsys.readouterr().err
    assert main(base + ["--types", "gaps,balance_beams", "--envs", "6", "--recording", str(d / "f.pt")]) == 2
    assert "multiple of the 4" in capsys.readouterr().err


def test_the_recording_keeps_the_teachers_actions_and_the_estimators_targets(small):
    from sparsewalk.algo.paper_ppo import targets_from_critic, teacher_input
    from sparsewalk.eval.policy_io import load_policy

    rec = small["rec"]
    assert rec.has_student_targets and rec.critic.shape == (30, 5, 713) and rec.foot.shape == (30, 5, 100)
    teacher = load_policy(small["teacher"])[0]
    crit = rec.critic.float()
    want = teacher.action_mean(teacher_input(rec.history.float(), crit))
    torch.testing.assert_close(rec.teacher_mu.float(), want, atol=2e-3, rtol=2e-3)
    tg = targets_from_critic(crit)
    torch.testing.assert_close(tg["hb"], rec.hb.float())
    torch.testing.assert_close(tg["hf"], rec.foot.float())  # foot_target 'heightmap': H^f itself
    # o_t+1: the next step's o_t within an episode (at an episode end, the final observation instead)
    live = ~rec.dones[:-1]
    assert live.sum() > 100
    torch.testing.assert_close(rec.next_obs[:-1][live].float(), crit[1:, :, :45][live])


def test_offline_distillation_trains_every_block_but_the_critic_towards_the_teachers_actions(small):
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import evaluate_student, pretrain_student

    torch.manual_seed(0)
    rec, cfg = small["rec"], small["cfg"]
    pol = PaperPolicy.from_config(cfg)
    before = {n: p.detach().clone() for n, p in pol.named_parameters()}
    start = evaluate_student(pol, rec, cfg, torch.arange(5))
    rows = pretrain_student(pol, rec, cfg, epochs=8, batch_envs=5, chunk=10, lr=3e-3, lr_decay=0.2, val_share=0.0,
                            gt_share=0.5, progress=False)
    assert len(rows) == 8 and "val_action_mse" not in rows[0]
    assert rows[-1]["lr"] == pytest.approx(0.2 * 3e-3)  # the cosine ends at lr_decay x lr
    assert rows[-1]["train_action_mse"] < 0.5 * rows[0]["train_action_mse"]
    end = evaluate_student(pol, rec, cfg, torch.arange(5))
    assert end["val_action_mse"] < 0.5 * start["val_action_mse"] and end["val_mae"] < start["val_mae"]
    assert set(end["val_action_mse_cells"]) == {f"{t} L0" for t, _ in rec.cells}
    for n, p in pol.named_parameters():
        assert torch.equal(p, before[n]) == n.startswith(("critic", "log_std")), n
    # a recording from before session 20 (no teacher actions) is refused, and still loads for the T-RCr stage
    from sparsewalk.train.pretrain import Recording

    old = {k: v for k, v in rec.state_dict().items() if k not in Recording.STUDENT_FIELDS}
    old_rec = Recording.from_state_dict(old)
    assert not old_rec.has_student_targets
    with pytest.raises(ConfigError, match="record anew"):
        pretrain_student(pol, old_rec, cfg, epochs=1, progress=False)
    with pytest.raises(ConfigError, match="allowed 0 <= gt_share"):
        pretrain_student(pol, rec, cfg, epochs=1, gt_share=1.5, progress=False)
    # freeze_reconstructor: T-RCr stays as it is, the estimator and the actor still learn, and it trains again after
    before = {n: p.detach().clone() for n, p in pol.named_parameters()}
    pretrain_student(pol, rec, cfg, epochs=1, batch_envs=5, chunk=10, lr=3e-3, val_share=0.0, progress=False,
                     freeze_reconstructor=True)
    for n, p in pol.named_parameters():
        assert torch.equal(p, before[n]) == n.startswith(("critic", "log_std", "trcr.")), n
    assert all(p.requires_grad for p in pol.trcr.parameters())


def test_pretrain_command_stage_student_and_its_bad_input(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.eval.policy_io import load_policy

    d = small["dir"]
    args = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0", "--envs", "10", "--steps", "12",
            "--tiles", "1", "--epochs", "1", "--batch-envs", "4", "--out", str(d / "s.pt"), "--seed", "5",
            "--stage", "student"]
    assert main(args) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("val_mae_cm=") and "val_action_mse=" in last
    pol, _, payload = load_policy(d / "s.pt")
    assert payload["pretrain"]["stage"] == "student" and payload["pretrain"]["gt_share"] == 0.3
    assert main(args[:-1] + ["bogus"]) == 2
    assert "unknown stage 'bogus': allowed reconstructor, student" in capsys.readouterr().err
    assert main(args + ["--lr-decay", "0"]) == 2
    assert "0 < --lr-decay <= 1" in capsys.readouterr().err
    assert main(args[:-2] + ["--freeze-reconstructor"]) == 2  # --stage reconstructor
    assert "allowed it with --stage student" in capsys.readouterr().err


def test_a_driving_student_takes_the_steps_and_the_teachers_actions_are_still_recorded(small):
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import record_teacher_rollouts

    torch.manual_seed(1)
    student = PaperPolicy.from_config(small["cfg"]).eval()
    with torch.no_grad():
        student.actor[-1].bias.fill_(0.8)  # a student that acts nothing like the teacher
    rec = record_teacher_rollouts(str(small["teacher"]), small["cfg"], envs=5, steps=30, tiles=1, levels=(0,), seed=5,
                                  driver=student, driver_share=1.0, progress=False)
    base = small["rec"]  # the same tiles and seed, the teacher driving
    torch.testing.assert_close(rec.history[0], base.history[0])
    assert (rec.history[10:].float() - base.history[10:].float()).abs().max() > 0.1  # other states
    teacher = load_policy(small["teacher"])[0]
    want = teacher.action_mean(teacher_input(rec.history.float(), rec.critic.float()))
    torch.testing.assert_close(rec.teacher_mu.float(), want, atol=2e-3, rtol=2e-3)
    with pytest.raises(ConfigError, match="allowed 0 <= driver_share"):
        record_teacher_rollouts(str(small["teacher"]), small["cfg"], envs=5, steps=2, tiles=1, levels=(0,),
                                driver=student, driver_share=2.0, progress=False)


def test_a_teacher_actor_on_the_drivers_map_can_drive_and_the_labelling_teachers_actions_are_recorded(small):
    """``driver_teacher_actor``: another hmap_gt policy's actor, on the driving student's reconstruction, takes the
    steps (``GraftActor``); the labels are still the recording teacher's on the exact maps."""
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import record_teacher_rollouts

    path = small["dir"] / "other.pt"
    _tiny_teacher(path, 4, lambda actor: actor[-1].bias.fill_(0.8))  # an actor nothing like the labelling teacher
    student = PaperPolicy.from_config(small["cfg"]).eval()
    rec = record_teacher_rollouts(str(small["teacher"]), small["cfg"], envs=5, steps=30, tiles=1, levels=(0,), seed=5,
                                  driver=student, driver_share=1.0, driver_teacher_actor=str(path), progress=False)
    base = small["rec"]
    torch.testing.assert_close(rec.history[0], base.history[0])
    assert (rec.history[10:].float() - base.history[10:].float()).abs().max() > 0.1
    own = record_teacher_rollouts(str(small["teacher"]), small["cfg"], envs=5, steps=30, tiles=1, levels=(0,),
                                  seed=5, driver=student, driver_share=1.0, progress=False)
    assert (rec.history[10:].float() - own.history[10:].float()).abs().max() > 0.1  # not the student's own actor
    teacher = load_policy(small["teacher"])[0]
    want = teacher.action_mean(teacher_input(rec.history.float(), rec.critic.float()))
    torch.testing.assert_close(rec.teacher_mu.float(), want, atol=2e-3, rtol=2e-3)


def test_a_label_pair_labels_and_drives_the_recording_with_the_teachers_actor_on_its_own_map(small):
    """``label_pair``: the labels are the teacher's actor on that student's reconstruction, the pair of
    ``driver_teacher_actor``, and the pair takes the steps: the same states as that pair driving, other labels."""
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import record_teacher_rollouts

    teacher = small["dir"] / "mapped.pt"  # an actor that reads the maps: a reconstruction and the exact map differ
    _tiny_teacher(teacher, 4, lambda actor: actor[0].weight[:, small["rec"].history.shape[-1]:].mul_(20))
    torch.manual_seed(3)
    student = PaperPolicy.from_config(small["cfg"]).eval()
    kw = {"envs": 5, "steps": 30, "tiles": 1, "levels": (0,), "seed": 5, "progress": False}
    paired = record_teacher_rollouts(str(teacher), small["cfg"], label_pair=student, **kw)
    driven = record_teacher_rollouts(str(teacher), small["cfg"], driver=student, driver_share=1.0,
                                     driver_teacher_actor=str(teacher), **kw)
    torch.testing.assert_close(paired.history, driven.history)  # the pair drove both
    taken = paired.critic[1:, :, 33:45].float()  # o_t+1's previous action: the one taken at t
    kept = ~paired.dones[:-1]
    torch.testing.assert_close(taken[kept], paired.teacher_mu[:-1][kept].float(), atol=3e-3, rtol=3e-3)
    gap = (paired.teacher_mu.float() - driven.teacher_mu.float()).abs()  # on its map, not on the exact maps
    assert gap.mean() > 0.05


def test_pretrain_command_refuses_a_driver_share_without_a_driver(small, capsys):
    from sparsewalk.cli import main

    args = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0", "--envs", "5", "--out",
            str(small["dir"] / "x.pt"), "--driver-share", "0.5"]
    assert main(args) == 2
    assert "--driver-share 0.5 needs --driver" in capsys.readouterr().err
    assert main(args[:-2] + ["--driver-teacher-actor", str(small["teacher"])]) == 2
    assert "needs --driver (the student whose reconstruction that actor reads)" in capsys.readouterr().err
    assert main(args[:-2] + ["--label-pair", str(small["teacher"]), "--recording", str(small["dir"] / "r.pt"),
                             "--epochs", "0"]) == 2
    assert "--label-pair" in (err := capsys.readouterr().err) and "is not a depth student" in err


def test_recordings_concatenate_side_by_side_for_daggers_aggregated_data_set(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.train.pretrain import Recording

    a = small["rec"]
    b = Recording.from_state_dict({k: v[:, [4, 0]] if k in ("history", "hb", "dones", "frame", "critic", "teacher_mu",
                                                            "next_obs", "foot") else v
                                   for k, v in a.state_dict().items()} | {"cell": a.cell[[4, 0]]})
    c = Recording.concat([a, b])
    assert c.dones.shape == (30, 7) and len(c.frames) == 2 * len(a.frames) and c.has_student_targets
    torch.testing.assert_close(c.frames[c.frame[:, 5]], a.frames[a.frame[:, 4]])  # b's first env is a's last
    assert c.cell.tolist() == [0, 1, 2, 3, 4, 4, 0] and c.cells == a.cells
    with pytest.raises(ConfigError, match="equal length"):
        Recording.concat([a, Recording.from_state_dict({k: v[:10] if k not in ("frames", "cell", "cells") else v
                                                        for k, v in a.state_dict().items()})])
    # the command trains on --recording plus --extra-recordings; a missing one is named
    d = small["dir"]
    torch.save(a.state_dict(), d / "a.pt")
    torch.save(b.state_dict(), d / "b.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "a.pt"), "--extra-recordings",
            str(d / "b.pt"), "--epochs", "1", "--batch-envs", "4", "--out", str(d / "c.pt")]
    assert main(args) == 0
    assert "wrote " + str(d / "c.pt") + " (210 env steps recorded" in capsys.readouterr().out
    assert main(args[:6] + [str(d / "nope.pt")] + args[7:]) == 2
    assert "no recording at " + str(d / "nope.pt") in capsys.readouterr().err


def test_pretrain_epochs_0_records_only(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.train.pretrain import Recording

    d = small["dir"]
    args = ["pretrain", "--teacher", str(small["teacher"]), "--levels", "0", "--envs", "5", "--steps", "6",
            "--tiles", "1", "--epochs", "0", "--out", str(d / "never.pt"), "--seed", "5"]
    assert main(args) == 2  # nothing would be kept
    assert "--epochs=0" in capsys.readouterr().err
    assert main(args + ["--recording", str(d / "only.pt")]) == 0
    assert "nothing trained" in capsys.readouterr().out
    st = torch.load(d / "only.pt", weights_only=False)
    assert Recording.from_state_dict(st).steps == 30 and not (d / "never.pt").exists()
    assert main(args + ["--recording", str(d / "only.pt")]) == 2  # an existing recording: nothing to record
    assert "exists already" in capsys.readouterr().err
    # a round that records (the new file then mapped back from disk) and trains on it beside the earlier one
    more = args[:args.index("--epochs")] + ["--epochs", "1", "--batch-envs", "4", "--seed", "6", "--out",
                                           str(d / "s.pt"), "--recording", str(d / "new.pt"), "--extra-recordings",
                                           str(d / "only.pt")]
    assert main(more) == 0
    assert "(60 env steps recorded, 1 epochs)" in capsys.readouterr().out
    assert Recording.from_state_dict(torch.load(d / "new.pt", weights_only=False)).steps == 30


def test_relabel_recomputes_the_teacher_actions(small, capsys):
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.cli import main
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.train.pretrain import Recording

    d, rec = small["dir"], small["rec"]
    teacher = load_policy(small["teacher"])[0]
    other = Recording.from_state_dict(rec.state_dict() | {"teacher_mu": torch.zeros_like(rec.teacher_mu)})
    other.relabel(teacher)  # labelled by "another teacher" (zeros): back to this one's action means
    want = teacher.action_mean(teacher_input(rec.history.float(), rec.critic.float()))
    torch.testing.assert_close(other.teacher_mu.float(), want, atol=2e-3, rtol=2e-3)
    torch.save(Recording.from_state_dict(rec.state_dict() | {"teacher_mu": torch.zeros_like(rec.teacher_mu)})
               .state_dict(), d / "zeros.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "zeros.pt"), "--epochs", "1",
            "--batch-envs", "4", "--out", str(d / "r.pt"), "--relabel"]
    assert main(args + ["--stage", "student"]) == 0
    assert "relabelled 150 env steps" in capsys.readouterr().out
    assert json.loads((d / "r.json").read_text())["relabelled"] is True
    assert main(args) == 2  # the reconstructor's stage has no actions to learn
    assert "only --stage student" in capsys.readouterr().err
    short = Recording.from_state_dict(rec.state_dict() | {"critic": rec.critic[..., :-5]})  # other map grids
    with pytest.raises(ConfigError, match="the relabelling teacher takes .* inputs, but this recording gives"):
        short.relabel(teacher)


def test_relabel_by_a_teacher_that_saw_every_pit_at_one_depth_reads_the_recorded_exact_maps_its_way(small, capsys):
    """A recording of exact maps (the student's view) relabelled by a teacher trained with the campaign's view
    (floor -0.42, pits -1.0): the teacher sees each recorded map with its own view."""
    import dataclasses

    from sparsewalk.algo.paper_ppo import HB_SLICE, teacher_input
    from sparsewalk.cli import main
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.sensors.heightmap import coarser_view
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.pretrain import Recording
    from sparsewalk.train.trainer import teacher_on_maps

    d, rec = small["dir"], small["rec"]
    payload = ckpt.load(small["teacher"])
    payload["config"]["env"]["obs"].update(heightmap_floor=-0.42, heightmap_pit_value=-1.0)
    viewed = d / "viewed_teacher.pt"
    ckpt.save(viewed, {k: v for k, v in payload.items() if k not in ("format", "config_obj")})
    base, tcfg, _ = load_policy(str(viewed))
    student_cfg = get_preset("proposed_campaign")
    labeller = teacher_on_maps(base, tcfg, student_cfg, rec.history.shape[-1], str(viewed))
    critic = rec.critic.clone()
    critic[..., HB_SLICE.start:HB_SLICE.start + 80] = torch.linspace(-0.9, -0.5, 80).half()  # pits 0.2-0.6 m deep
    other = Recording.from_state_dict(rec.state_dict() | {"teacher_mu": torch.zeros_like(rec.teacher_mu),
                                                          "critic": critic})
    other.relabel(labeller)
    maps = critic.float()[..., HB_SLICE.start:]
    want = base.action_mean(torch.cat([rec.history.float(), coarser_view(maps, -0.42, -1.0)], -1))
    torch.testing.assert_close(other.teacher_mu.float(), want, atol=2e-3, rtol=2e-3)
    exact = base.action_mean(teacher_input(rec.history.float(), critic.float()))
    assert (want - exact).abs().max() > 1e-4, (want - exact).abs().max()
    # and through the command, which reads the recording's view from the student's config
    torch.save(other.state_dict(), d / "viewed_rec.pt")
    assert main(["pretrain", "--teacher", str(viewed), "--recording", str(d / "viewed_rec.pt"), "--epochs", "1",
                 "--batch-envs", "4", "--out", str(d / "rv.pt"), "--relabel", "--stage", "student"]) == 0
    assert "relabelled 150 env steps" in capsys.readouterr().out
    # a student whose maps read pits more coarsely than the teacher's cannot feed it
    coarse = dataclasses.replace(student_cfg, env=dataclasses.replace(student_cfg.env, obs=dataclasses.replace(
        student_cfg.env.obs, heightmap_floor=-0.3)))
    with pytest.raises(ckpt.CheckpointError, match="lower than -0.42 m"):
        teacher_on_maps(base, tcfg, coarse, rec.history.shape[-1], str(viewed))


def test_keep_epochs_writes_every_epochs_policy_for_averaging(small, capsys):
    from sparsewalk.cli import main

    d = small["dir"]
    torch.save(small["rec"].state_dict(), d / "k.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "k.pt"), "--epochs", "2",
            "--batch-envs", "4", "--out", str(d / "kept.pt"), "--keep-epochs"]
    assert main(args) == 0
    e1, e2, last = (torch.load(d / n, weights_only=False) for n in ("kept.epoch1.pt", "kept.epoch2.pt", "kept.pt"))
    assert (e1["pretrain"]["epochs_done"], e2["pretrain"]["epochs_done"]) == (1, 2)
    for k, v in last["policy"].items():  # the last epoch's file is OUT itself
        torch.testing.assert_close(e2["policy"][k], v)
    assert any(not torch.equal(e1["policy"][k], v) for k, v in e2["policy"].items())  # the second epoch trained
    assert main(args[:-3] + ["--out", str(d / "once.pt")]) == 0  # without the flag: OUT alone
    assert not list(d.glob("once.epoch*.pt"))


def test_edge_cells_mark_both_sides_of_every_drop_and_a_thin_slit_whole():
    from sparsewalk.algo.paper_ppo import edge_cells

    hb = torch.zeros(1, 33, 17)
    assert not edge_cells(hb).any()  # flat: no edges
    hb[0, 10:12] = -0.5  # a slit two cells wide across the map
    e = edge_cells(hb)[0]
    assert e[9:13].all() and not e[:8].any() and not e[14:].any()  # the slit and the cell on each side of it
    hb2 = torch.zeros(1, 33, 17)
    hb2[0, 10:12] = -0.05  # a 5 cm step is no drop
    assert not edge_cells(hb2).any()


def test_edge_weighted_map_loss_weighs_edge_cells_and_keeps_the_papers_loss_without_edges():
    from sparsewalk.algo.paper_ppo import map_losses

    torch.manual_seed(0)
    flat = torch.zeros(2, 33, 17)
    rough, refined = torch.randn(2, 33, 17), torch.randn(2, 33, 17)
    plain = map_losses(rough, refined, flat, True)
    for k, v in map_losses(rough, refined, flat, True, edge_weight=4.0).items():  # no edges: the paper's loss
        torch.testing.assert_close(v, plain[k])
    hb = torch.zeros(1, 33, 17)
    hb[0, 10:12] = -0.5
    miss = hb.clone()
    miss[0, 10:12] = 0.0  # the slit filled in: every error sits on edge cells
    L0 = map_losses(miss, miss, hb, True)
    L4 = map_losses(miss, miss, hb, True, edge_weight=4.0)
    n_edge, n = 4 * 17, 33 * 17
    torch.testing.assert_close(L0["refined_l1"], torch.tensor(0.5 * 2 * 17 / n))
    torch.testing.assert_close(L4["refined_l1"], torch.tensor(5 * 0.5 * 2 * 17 / (n + 4 * n_edge)))
    assert L4["refined_l1"] > 2 * L0["refined_l1"] and L4["rough_mse"] > 2 * L0["rough_mse"]


def test_pretrain_recon_edge_weight_is_written_into_the_students_config_and_refuses_negatives(small, capsys):
    from sparsewalk.cli import main

    d = small["dir"]
    torch.save(small["rec"].state_dict(), d / "e.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "e.pt"), "--epochs", "1",
            "--batch-envs", "4", "--out", str(d / "edge.pt")]
    assert main(args + ["--recon-edge-weight", "3"]) == 0
    out = torch.load(d / "edge.pt", weights_only=False)
    assert out["config"]["model"]["recon_edge_weight"] == 3.0
    assert json.loads((d / "edge.json").read_text())["recon_edge_weight"] == 3.0
    assert main(args[:-1] + [str(d / "plain.pt")]) == 0  # not given: the paper's unweighted loss
    assert torch.load(d / "plain.pt", weights_only=False)["config"]["model"]["recon_edge_weight"] == 0.0
    assert main(args + ["--recon-edge-weight", "-2"]) == 2
    assert "--recon-edge-weight >= 0 or -1" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="recon_edge_weight"):
        dataclasses.replace(small["cfg"].model, recon_edge_weight=-1.0)


def test_pretrain_new_reconstructor_starts_t_rcr_afresh_around_another_cnn_and_keeps_the_rest(small, capsys):
    from sparsewalk.cli import main
    from sparsewalk.eval.policy_io import load_policy

    d = small["dir"]
    torch.save(small["rec"].state_dict(), d / "n.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "n.pt"), "--epochs", "1",
            "--batch-envs", "4"]
    assert main(args + ["--out", str(d / "base.pt")]) == 0
    base, _, _ = load_policy(d / "base.pt")
    assert main(args + ["--student", str(d / "base.pt"), "--new-reconstructor", "fine", "--out", str(d / "f.pt")]) == 0
    fine, cfg, payload = load_policy(d / "f.pt")  # loads as what its config says: the fine CNN
    assert cfg.model.depth_cnn == "fine" and payload["pretrain"]["new_reconstructor"] == "fine"
    assert fine.trcr.cnn.out_dim == 1536 and fine.trcr.memory.cell.weight_ih.shape[1] == 1536 + 64
    kept = fine.state_dict()
    for name, a in base.state_dict().items():
        if not name.startswith("trcr."):  # the student's other blocks as they were: only T-RCr trained
            torch.testing.assert_close(a, kept[name], msg=name)
    # the same CNN afresh: T-RCr's weights are new ones, not the student's
    from sparsewalk.train.pretrain import fresh_reconstructor

    paper, pcfg = fresh_reconstructor(base, cfg, "paper", seed=0)
    assert pcfg.model.depth_cnn == "paper" and not torch.equal(paper.trcr.rough[0].weight, base.trcr.rough[0].weight)
    torch.testing.assert_close(paper.actor[0].weight, base.actor[0].weight)
    bad = ["--student", str(d / "base.pt"), "--new-reconstructor", "coarse", "--out", str(d / "c.pt")]
    assert main(args + bad) == 2
    assert "unknown depth CNN 'coarse': allowed paper, mid, fine" in capsys.readouterr().err


def test_pretrain_val_recording_holds_out_another_recordings_envs_and_trains_on_every_env(small, capsys, monkeypatch):
    from sparsewalk.cli import main
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train import pretrain as pt

    rec = pt.Recording.concat([small["rec"], small["rec"]])  # 2 envs a cell: the default split holds one out
    other = dataclasses.replace(small["rec"], **{k: getattr(small["rec"], k)[:20] for k in
                                                 ("history", "hb", "dones", "frame", "critic", "teacher_mu",
                                                  "next_obs", "foot")})
    trained = set()
    replay = pt._replay

    def spy(policy, r, envs, *a):
        if torch.is_grad_enabled():  # a training step, not an evaluation
            trained.update(envs.tolist())
        return replay(policy, r, envs, *a)

    monkeypatch.setattr(pt, "_replay", spy)
    for val_rec, envs in ((None, 5), (other, 10)):
        trained.clear()
        torch.manual_seed(0)
        pol = PaperPolicy.from_config(small["cfg"])
        rows = pt.pretrain_reconstructor(pol, rec, epochs=1, batch_envs=4, chunk=10, progress=False, val_rec=val_rec)
        assert len(trained) == envs  # with another recording held out, every env of this one trains
        held = pt._held_out(rec, 0.1)[1] if val_rec is None else torch.arange(5)
        expect = pt.evaluate_reconstructor(pol, rec if val_rec is None else other, held)["val_mae"]
        assert rows[0]["val_mae"] == pytest.approx(expect, rel=1e-5)
    # the command: the path is written into OUT.json, and a missing file is refused before anything is read
    d = small["dir"]
    torch.save(small["rec"].state_dict(), d / "t.pt")
    torch.save(other.state_dict(), d / "v.pt")
    args = ["pretrain", "--teacher", str(small["teacher"]), "--recording", str(d / "t.pt"), "--epochs", "1",
            "--batch-envs", "4", "--out", str(d / "vr.pt")]
    assert main(args + ["--val-recording", str(d / "v.pt")]) == 0
    info = json.loads((d / "vr.json").read_text())
    assert info["val_recording"] == str(d / "v.pt") and "val_mae" in info["rows"][0]
    capsys.readouterr()
    assert main(args + ["--val-recording", str(d / "missing.pt")]) == 2
    err = capsys.readouterr().err
    assert "--val-recording" in err and "does not exist" in err


def test_map_error_layout_script_agrees_with_the_reconstructors_mae_and_plots(small, tmp_path, load_script):
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train.pretrain import evaluate_reconstructor

    mod = load_script("map_error_layout")
    torch.manual_seed(0)
    pol = PaperPolicy.from_config(small["cfg"])
    rec, envs = small["rec"], torch.arange(5)
    acc = mod.layout(pol, rec, envs, chunk=7)
    s = mod.summary(acc)
    # one env per type: each type's MAE over its cells and steps is the pretrain evaluation's MAE of that env
    per = evaluate_reconstructor(pol, rec, envs)["val_mae_cells"]
    for t, lv in rec.cells:
        assert s[t]["mae_cm"] == pytest.approx(100 * per[f"{t} L{lv}"], rel=1e-4)
        bands = [v for k, v in s[t].items() if k != "mae_cm"]
        assert sum(b["share_of_error"] for b in bands) == pytest.approx(1.0)
        a = acc[t]
        torch.testing.assert_close(a["n_foot"] + a["n_pit"], a["n"])  # every cell is a foothold or a pit cell
        assert a["abs"].sum() >= a["signed"].abs().sum() - 1e-9
    mod.plot(acc, tmp_path / "layout.png", "test")
    assert (tmp_path / "layout.png").stat().st_size > 10_000


def test_refine_capacity_script_replays_the_students_maps_and_its_arms_learn(small, load_script):
    from sparsewalk.algo.actor_critic import mlp
    from sparsewalk.models.paper import PaperPolicy, UNetRefine
    from sparsewalk.train.pretrain import evaluate_reconstructor

    mod = load_script("refine_capacity")
    torch.manual_seed(0)
    pol = PaperPolicy.from_config(small["cfg"])
    rec = small["rec"]
    rough, refined, z = mod.rough_and_refined(pol, rec, chunk=7)
    assert rough.shape == refined.shape == rec.hb.shape and z.shape == (*rec.dones.shape, 128)
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    with torch.no_grad():  # z^depth is what the rough decoder reads
        torch.testing.assert_close(pol.trcr.rough(flat(z).float()).view_as(flat(rough)), flat(rough).float(),
                                   atol=3e-3, rtol=0)
    # the replayed H^refined is the pretrain evaluation's, and the student's U-Net maps H^rough onto it
    ref = evaluate_reconstructor(pol, rec, torch.arange(rec.dones.shape[1]))["val_mae"]
    s = mod.scores(flat(refined), flat(rec.hb), batch=40)
    assert s["mae_cm"] == pytest.approx(100 * ref, rel=2e-3)
    torch.testing.assert_close(mod.apply(pol.trcr.refine, flat(rough)), flat(refined).float(), atol=2e-3, rtol=0)
    # a fresh U-Net trained on (H^rough, H^b) fits them better than it did at its random start
    net = UNetRefine(4)
    before = mod.scores(mod.apply(net, flat(rough)), flat(rec.hb))["mae_cm"]
    secs = mod.train_arm(net, flat(rough), flat(rec.hb), steps=60, batch=64, lr=3e-3, edge_weight=3.0,
                         gen=torch.Generator().manual_seed(0))
    assert secs > 0 and mod.scores(mod.apply(net, flat(rough)), flat(rec.hb))["mae_cm"] < before
    # a rough decoder trained on z^depth reads the maps better than at its random start
    dec = mlp(128, (32,), 561)
    before = mod.scores(dec(flat(z).float()).detach().view_as(flat(rough)), flat(rec.hb))["mae_cm"]
    mod.train_decoder(dec, flat(z), flat(rec.hb), steps=60, batch=64, lr=3e-3, edge_weight=3.0, loss="l1",
                      gen=torch.Generator().manual_seed(0))
    assert mod.scores(dec(flat(z).float()).detach().view_as(flat(rough)), flat(rec.hb))["mae_cm"] < before
    # the command line: a U-Net arm and a decoder arm on a recording file, each scored in the written JSON
    from sparsewalk.train import checkpoint as ckpt

    ckpt.save(small["dir"] / "student.pt", {"config": small["cfg"].to_dict(), "iteration": 0, "env_steps": 0,
                                            "wall_time": 0.0, "policy": pol.state_dict()})
    torch.save(rec.state_dict(), small["dir"] / "rec.pt")
    common = ["--checkpoint", str(small["dir"] / "student.pt"), "--recording", str(small["dir"] / "rec.pt"),
              "--steps", "3", "--batch", "16", "--val-share", "0.2"]
    with pytest.raises(ConfigError, match="no env held out"):  # one env a cell: nothing to hold out
        mod.main(common + ["--out", str(small["dir"] / "x")])
    common[3:4] = [str(small["dir"] / "rec.pt")] * 2  # two envs a cell: one of each held out
    assert mod.main(common + ["--channels", "4", "--out", str(small["dir"] / "u")]) == 0
    assert mod.main(common + ["--decoders", "own", "L1:32", "pool@32", "--out", str(small["dir"] / "d")]) == 0
    u, d = (json.loads((small["dir"] / f"{n}.json").read_text())["rows"] for n in ("u", "d"))
    assert {"own", "fresh C=4", "refined (the student's)"} <= set(u)
    assert {"rough decoder own", "rough decoder L1:32", "rough decoder pool@32"} <= set(d) and "own" not in d
    with pytest.raises(SystemExit, match="unknown input 'gru'"):
        mod.main(common + ["--decoders", "gru@32", "--out", str(small["dir"] / "x")])
    # the CNN's cut at its end is the features the memory reads
    cut = mod.frame_features(pol, rec, "cnn")
    torch.testing.assert_close(cut.float(), pol.trcr.cnn(rec.frames.float()), atol=2e-3, rtol=0)
    assert mod.frame_features(pol, rec, "pool").shape == (len(rec.frames), 768)
    assert all(r["mae_cm"] > 0 for r in (*u.values(), *d.values()))


def test_depth_cnn_probe_pairs_each_frame_with_its_first_step_and_both_cnns_learn(small, load_script):
    mod = load_script("depth_cnn_probe")
    rec = small["rec"]
    idx, t, n = mod.frame_pairs(rec)
    assert len(idx) == len(rec.frame.unique())
    for f, ti, ni in zip(idx.tolist(), t.tolist(), n.tolist()):  # the first step that shows each pair
        assert rec.frame[ti, ni] == f and not (rec.frame[:ti] == f).any()
    for kind in ("paper", "mid", "fine"):
        net = mod.probe(kind, *rec.frames.shape[1:])
        assert net(rec.frames[:3].float()).shape == (3, (33 - mod.SEEN_FROM_ROW) * 17)
    assert mod.SEEN_FROM_ROW == 20  # x = -0.5 + 0.05 * 20 = 0.5 m
    torch.save(rec.state_dict(), small["dir"] / "rec.pt")
    args = ["--steps", "2", "--batch", "4", "--out", str(small["dir"] / "p")]
    with pytest.raises(ConfigError, match="no env held out"):  # one env a cell: nothing to hold out
        mod.main(["--recording", str(small["dir"] / "rec.pt")] + args)
    assert mod.main(["--recording", str(small["dir"] / "rec.pt"), str(small["dir"] / "rec.pt")] + args) == 0
    rows = json.loads((small["dir"] / "p.json").read_text())["rows"]
    assert set(rows) == {"paper", "fine"} and all(0 < r["mae_cm"] < 200 for r in rows.values())
    assert rows["fine"]["params"] > rows["paper"]["params"]
    # held out by tile: another recording's pairs, all of them, and every pair of this one trains
    r = str(small["dir"] / "rec.pt")
    vargs = ["--recording", r, "--val-recording", r, "--arms", "mid"]
    assert mod.main(vargs + args) == 0
    out = json.loads((small["dir"] / "p.json").read_text())
    assert set(out["rows"]) == {"mid"} and out["train_pairs"] == out["val_pairs"] == len(idx)
