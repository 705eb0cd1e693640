"""The paper's model: module shapes, ablation presets, recurrent resets, AdaSmpl, single-stage training."""

import dataclasses
import math
from pathlib import Path

import pytest
import torch

from sparsewalk.config import ConfigError, ModelConfig, get_preset
from sparsewalk.models.paper import DepthCNN, Fusion, MapEncoder, PaperPolicy, UNetRefine
from sparsewalk.train.checkpoint import config_diff

ABLATION_DIFFS = {
    "no_adasmpl": ["model.adasmpl"],
    "no_ftedge": ["env.rewards.feet_edge"],
    "no_terprog": ["env.curriculum.progressive"],
    "no_trcr": ["model.map_source"],
    "no_prop": ["model.trcr_proprio"],
    "no_gru": ["model.trcr_memory"],
    "no_refine": ["model.refine"],
    "no_hf": ["model.foot_target"],
}


# HMap GT is the upper bound of Zhang et al. 2023 (the paper cites it, it is not the proposed architecture fed
# the ground truth): proprioception + ground-truth H^b, H^f into an MLP actor, and no camera.
# (and the default run length: that of its published run)
ABLATION_DIFFS["hmap_gt"] = ["env.depth.enabled", "env.policy_heightmaps", "model.kind", "train.max_iterations"]


@pytest.mark.parametrize("name", sorted(ABLATION_DIFFS))
def test_each_ablation_differs_from_proposed_only_in_its_name(name):
    diffs = config_diff(get_preset("proposed"), get_preset(name), ignore=("preset", "train.run_dir"))
    assert sorted(d.split(":")[0] for d in diffs) == ABLATION_DIFFS[name]


def test_the_campaign_student_takes_the_campaign_teachers_settings_and_nothing_else():
    ignore = ("preset", "train.run_dir", "train.max_iterations")
    teacher = config_diff(get_preset("hmap_gt"), get_preset("hmap_gt_campaign"), ignore=ignore)
    student = config_diff(get_preset("proposed"), get_preset("proposed_campaign"), ignore=ignore)
    assert teacher and sorted(student) == sorted(teacher)


def test_every_preset_sets_its_published_run_length():
    from sparsewalk.config.presets import PRESETS

    lengths = {name: make().train.max_iterations for name, make in PRESETS.items()}
    assert lengths.pop("flat_blind") == 500 and lengths.pop("hmap_gt") == 400
    assert lengths.pop("hmap_gt_campaign") == 4000  # a campaign across sessions, resumed
    assert lengths.pop("proposed_campaign") == 4000
    assert set(lengths.values()) == {3000}  # proposed and its ablations: no single published run


def test_table5_cnn_shapes():
    assert DepthCNN(2, 58, 87)(torch.zeros(3, 2, 58, 87)).shape == (3, 128)
    assert DepthCNN().out_dim == 128
    for kind, dim in (("mid", 64 * 2 * 3), ("fine", 64 * 4 * 6)):  # no stride-4 max-pool: more cells kept
        cnn = DepthCNN(2, 58, 87, kind)
        assert cnn(torch.zeros(3, 2, 58, 87)).shape == (3, dim) and cnn.out_dim == dim
    with pytest.raises(ValueError, match="unknown depth CNN 'coarse': one of"):
        DepthCNN(kind="coarse")
    assert MapEncoder()(torch.zeros(3, 33, 17)).shape == (3, 45, 64)  # 45 tokens, one per local zone
    u = UNetRefine(8)
    x = torch.randn(3, 33, 17)
    assert u(x).shape == (3, 33, 17)


def make_policy(**kw):
    torch.manual_seed(0)
    return PaperPolicy(ModelConfig(kind="paper", **kw), 10, 713, (2, 58, 87))


@pytest.mark.parametrize("tokens", [45, 1])
def test_fusion_equals_the_textbook_attention_layer_then_pooling(tokens):
    """Fusion pools the attention rows before the value product (a speed-up): outputs and every gradient equal
    the plain pre-norm layer x + attn_out(SDPA(q, k, v)) pooled to [x_0, mean of x_1..], in float64."""
    torch.manual_seed(0)
    f = Fusion().double()
    for prm in f.parameters():  # away from the zero-ish init, so that every term matters
        prm.data.normal_(0.0, 0.3)

    def textbook(z_prop, tok):
        x = torch.cat([f.prop_token(z_prop)[:, None], tok], 1)
        q, k, v = f.qkv(f.norm(x))[:, None].chunk(3, -1)
        x = x + f.attn_out(torch.nn.functional.scaled_dot_product_attention(q, k, v)[:, 0])
        pooled = torch.cat([x[:, 0], x[:, 1:].mean(1)], -1)
        return f.out(torch.nn.functional.elu(f.mlp(pooled)))

    results = []
    for fn in (f, textbook):
        torch.manual_seed(1)
        z = torch.randn(64, 128, dtype=torch.float64, requires_grad=True)
        tok = torch.randn(64, tokens, 64, dtype=torch.float64, requires_grad=True)
        f.zero_grad()
        y = fn(z, tok)
        (y * torch.linspace(-1, 1, y.numel()).view_as(y)).sum().backward()
        results.append([y.detach(), z.grad, tok.grad] + [prm.grad.clone() for prm in f.parameters()])
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_step_shapes_for_every_variant():
    B = 4
    for kw, refined in [({}, True), ({"map_source": "ground_truth"}, False), ({"map_source": "depth_gru"}, False),
                        ({"refine": False}, True), ({"foot_target": "clearance"}, True)]:
        pol = make_policy(**kw)
        out = pol.step(torch.randn(B, 450), torch.rand(B, 2, 58, 87) - 0.5, pol.initial_state(B),
                       gt_map=torch.randn(B, 33, 17), use_gt=torch.zeros(B, dtype=torch.bool))
        assert out["mean"].shape == (B, 12)
        assert (out["refined"] is not None) == refined
        assert out["est"]["hf"].shape == (B, 4 if kw.get("foot_target") == "clearance" else 100)
        assert out["est"]["next_obs"].shape == (B, 45) and out["est"]["v"].shape == (B, 3)
        assert out["state"]["prop"].shape == (B, 128) and out["state"]["trcr"].shape == (B, 128)


def test_ground_truth_map_replaces_the_reconstruction_where_asked():
    pol = make_policy()
    B = 4
    args = (torch.randn(B, 450), torch.rand(B, 2, 58, 87) - 0.5, pol.initial_state(B))
    gt = torch.randn(B, 33, 17)
    recon = pol.step(*args, gt_map=gt, use_gt=torch.zeros(B, dtype=torch.bool))["mean"]
    truth = pol.step(*args, gt_map=gt, use_gt=torch.ones(B, dtype=torch.bool))["mean"]
    mixed = pol.step(*args, gt_map=gt, use_gt=torch.tensor([True, False, True, False]))["mean"]
    torch.testing.assert_close(mixed[[0, 2]], truth[[0, 2]])
    torch.testing.assert_close(mixed[[1, 3]], recon[[1, 3]])
    assert not torch.allclose(recon, truth)


def _storage(T, N, dones):
    from sparsewalk.algo.paper_ppo import SequenceStorage

    st = SequenceStorage(T, N, 450, 713, (2, 58, 87), 100, 96)
    g = torch.Generator().manual_seed(0)
    st.history = torch.randn(T, N, 450, generator=g)
    st.critic_obs = torch.randn(T, N, 713, generator=g)
    st.depth = (torch.rand(T, N, 2, 58, 87, generator=g) - 0.5).half()
    st.new_frame = torch.rand(T, N, generator=g) < 0.3
    st.dones = dones
    st.h0 = {"prop": torch.randn(N, 128, generator=g), "trcr": torch.randn(N, 128, generator=g)}
    return st


def test_recurrent_state_resets_at_episode_ends_in_the_replay():
    from sparsewalk.algo.paper_ppo import PaperPPO

    pol = make_policy()
    pol.eval()
    T, N = 6, 3
    dones = torch.zeros(T, N)
    dones[2, 0] = 1.0  # env 0's episode ends at step 2: step 3 starts from a zero state
    st = _storage(T, N, dones)
    st.new_frame[3] = True  # a reset brings a fresh frame
    ppo = PaperPPO(pol, get_preset("proposed").ppo, pol.cfg)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        full = ppo.replay(st, torch.arange(N), g)
        tail = _storage(T - 3, N, dones[3:])
        for k in ("history", "critic_obs", "depth", "new_frame"):
            setattr(tail, k, getattr(st, k)[3:].clone())
        tail.h0 = {"prop": torch.zeros(N, 128), "trcr": torch.zeros(N, 128)}
        fresh = ppo.replay(tail, torch.arange(N), g)
    for k in ("mean", "refined"):
        torch.testing.assert_close(full[k][3:, 0], fresh[k][:, 0], rtol=1e-5, atol=1e-5)
        assert not torch.allclose(full[k][3:, 1], fresh[k][:, 1], atol=1e-4)  # env 1 kept its memory


def _rollout(T: int, N: int, seed: int):
    """A (T, N) sequence storage with no episode ends and random PPO fields (actions, log-probs, values, returns,
    advantages), and the generator that drew them."""
    st = _storage(T, N, torch.zeros(T, N))
    g = torch.Generator().manual_seed(seed)
    st.actions, st.mu = torch.randn(T, N, 12, generator=g), torch.randn(T, N, 12, generator=g)
    st.sigma = torch.ones(T, N, 12)
    st.log_probs = torch.randn(T, N, generator=g)
    st.values, st.returns, st.advantages = (torch.randn(T, N, generator=g) for _ in range(3))
    st.next_valid = torch.ones(T, N)
    return st, g


def test_joint_minibatches_limits_the_full_replays_and_the_rest_is_ppo_on_recorded_actor_inputs():
    """model.joint_minibatches = 1: one minibatch takes the joint step on every loss, the others a PPO step on
    the actor inputs the rollout recorded; on the same parameters both give the same PPO terms."""
    import dataclasses

    from sparsewalk.algo.paper_ppo import PaperPPO

    pol = make_policy()
    T, N = 4, 4
    st, g = _rollout(T, N, seed=2)
    ppo_cfg = dataclasses.replace(get_preset("proposed").ppo, epochs=2, minibatches=2)
    ppo = PaperPPO(pol, ppo_cfg, dataclasses.replace(pol.cfg, joint_minibatches=1))
    with torch.no_grad():
        st.actor_in = ppo.replay(st, torch.arange(N), g)["actor_in"]
        envs = torch.arange(2)
        full, cheap = ppo.losses(st, envs, g), ppo.actor_losses(st, envs)
    for k in ("surrogate", "value", "entropy", "approx_kl"):
        torch.testing.assert_close(full[k], cheap[k], rtol=1e-5, atol=1e-6)
    assert "rough_mse" in full and "rough_mse" not in cheap

    calls = {"losses": 0, "actor_losses": 0}
    for name in calls:
        fn = getattr(ppo, name)
        setattr(ppo, name, lambda *a, _fn=fn, _n=name: (calls.__setitem__(_n, calls[_n] + 1), _fn(*a))[1])
    unet = [p.detach().clone() for p in pol.trcr.parameters()]
    actor = [p.detach().clone() for p in pol.actor.parameters()]
    stats = ppo.update(st, g)
    assert calls == {"losses": 1, "actor_losses": 3} and stats["ppo/joint_minibatches"] == 1.0
    assert any(not torch.equal(a, b) for a, b in zip(unet, pol.trcr.parameters()))  # the joint step trained T-RCr
    assert any(not torch.equal(a, b) for a, b in zip(actor, pol.actor.parameters()))
    assert math.isfinite(stats["loss/rough_mse"]) and math.isfinite(stats["loss/surrogate"])

    ppo.model = dataclasses.replace(pol.cfg, joint_minibatches=0)  # 0: every minibatch is a joint step
    calls.update(losses=0, actor_losses=0)
    assert ppo.update(st, g)["ppo/joint_minibatches"] == 4.0 and calls == {"losses": 4, "actor_losses": 0}


def test_trcr_epochs_train_the_reconstructor_alone_on_the_replayed_rollout():
    """model.trcr_epochs = K: after the joint epochs, K more epochs replay T-RCr alone; those steps change only
    T-RCr's parameters, match the joint replay's reconstruction, and lower the reconstruction loss."""
    from sparsewalk.algo.paper_ppo import PaperPPO

    pol = make_policy(trcr_epochs=2)
    T, N = 5, 4
    dones = torch.zeros(T, N)
    dones[1, 2] = 1.0  # a reset inside the rollout: the T-RCr replay must zero its memory like the full one
    st = _storage(T, N, dones)
    st.next_valid = torch.ones(T, N)
    g = torch.Generator().manual_seed(3)
    ppo = PaperPPO(pol, dataclasses.replace(get_preset("proposed").ppo, epochs=1, minibatches=2), pol.cfg)
    envs = torch.arange(N)
    with torch.no_grad():
        full, only = ppo.losses(st, envs, g), ppo.reconstruction_losses(st, envs)
    torch.testing.assert_close(only["trcr_rough_mse"], full["rough_mse"])
    torch.testing.assert_close(only["trcr_refined_l1"], full["refined_l1"])

    calls = {"losses": 0, "reconstruction_losses": 0}
    for name in calls:
        fn = getattr(ppo, name)
        setattr(ppo, name, lambda *a, _fn=fn, _n=name: (calls.__setitem__(_n, calls[_n] + 1), _fn(*a))[1])
    stats = ppo.update(st, g)
    assert calls == {"losses": 2, "reconstruction_losses": 4}  # 1 epoch x 2 minibatches, then 2 x 2 T-RCr-only
    assert math.isfinite(stats["loss/trcr_refined_l1"]) and math.isfinite(stats["loss/rough_mse"])

    trcr_ids = {id(p) for p in pol.trcr.parameters()}
    before = {n: p.detach().clone() for n, p in pol.named_parameters()}
    with torch.no_grad():
        first = float(ppo.reconstruction_losses(st, envs)["total"])
    for _ in range(15):
        ppo._step(ppo.reconstruction_losses(st, envs)["total"])
    changed = {n for n, p in pol.named_parameters() if not torch.equal(before[n], p)}
    assert changed and all(id(dict(pol.named_parameters())[n]) in trcr_ids for n in changed)
    assert any(n.startswith("trcr.refine") for n in changed) and any(n.startswith("trcr.cnn") for n in changed)
    with torch.no_grad():
        assert float(ppo.reconstruction_losses(st, envs)["total"]) < first


def test_trcr_epochs_need_a_reconstructor():
    with pytest.raises(ConfigError, match="trcr_epochs"):
        cfg = get_preset("hmap_gt")
        dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, trcr_epochs=1))
    with pytest.raises(ConfigError, match="trcr_epochs"):
        ModelConfig(trcr_epochs=-1)


@pytest.mark.parametrize("kw", [{}, {"map_source": "ground_truth"}, {"map_source": "depth_gru"}, {"refine": False},
                                {"trcr_memory": "mlp"}, {"trcr_proprio": False}, {"depth_cnn": "fine"}])
def test_sequence_equals_step_by_step(kw):
    """PaperPolicy.sequence (the replay: only the GRUs step by step) is the same maths as T calls of step with the
    states zeroed after each episode end, the latent's sampled noise included."""
    pol = make_policy(**kw)
    T, B = 7, 3
    g = torch.Generator().manual_seed(3)
    history, depth = torch.randn(T, B, 450, generator=g), torch.rand(T, B, 2, 58, 87, generator=g) - 0.5
    gt = torch.randn(T, B, 33, 17, generator=g)
    use_gt = torch.rand(T, B, generator=g) < 0.5
    dones = torch.zeros(T, B)
    dones[2, 0] = dones[4, 2] = 1.0
    h0 = {"prop": torch.randn(B, 128, generator=g), "trcr": torch.randn(B, 128, generator=g)}
    with torch.no_grad():
        seq = pol.sequence(history, h0, dones, gt_map=gt, use_gt=use_gt, sample=True,
                           gen=torch.Generator().manual_seed(5), depth=depth)
        gen, h, steps = torch.Generator().manual_seed(5), dict(h0), []
        for t in range(T):
            out = pol.step(history[t], depth[t], h, gt_map=gt[t], use_gt=use_gt[t], sample=True, gen=gen)
            h = {k: v * (1 - dones[t])[:, None] for k, v in out["state"].items()}
            steps.append(out)
    for k in ("mean", "actor_in", "rough", "refined"):
        if steps[0][k] is None:
            assert seq[k] is None
        else:
            torch.testing.assert_close(seq[k], torch.stack([o[k] for o in steps]), rtol=1e-5, atol=1e-5)
    for k in steps[0]["est"]:
        torch.testing.assert_close(seq[k], torch.stack([o["est"][k] for o in steps]), rtol=1e-5, atol=1e-5)
    for k in h:
        torch.testing.assert_close(seq["state"][k], h[k], rtol=1e-5, atol=1e-5)
    if pol.trcr is not None:  # T-RCr's own replay (its training alone): the same maps and states
        rec = pol.reconstruct_sequence(history, h0, dones, pol.trcr.cnn(depth.flatten(0, 1)).view(T, B, -1))
        for k in ("rough", "refined"):
            torch.testing.assert_close(rec[k], seq[k], rtol=1e-5, atol=1e-5)
        for k in h:
            torch.testing.assert_close(rec["state"][k], h[k], rtol=1e-5, atol=1e-5)


def test_map_tokens_carry_their_zone_and_old_checkpoints_load_unchanged():
    """ModelConfig.map_positions: a learnable embedding per map token, zero at the start; a state dict written
    without it (before session 21) loads with zeros and acts as the model without positions."""
    old = make_policy(map_positions=False)
    new = make_policy()
    assert old.estimator.map_encoder.pos is None and new.estimator.map_encoder.pos.shape == (45, 64)
    new.load_state_dict(old.state_dict())  # no 'pos' key in it
    assert torch.count_nonzero(new.estimator.map_encoder.pos) == 0
    B = 3
    args = (torch.randn(B, 450), torch.rand(B, 2, 58, 87) - 0.5, old.initial_state(B))
    gt = torch.randn(B, 33, 17)
    with torch.no_grad():
        torch.testing.assert_close(new.step(*args, gt_map=gt)["mean"], old.step(*args, gt_map=gt)["mean"])
        # with an embedding, the same patch in another zone gives another token: a bag of patches has none
        enc = new.estimator.map_encoder
        enc.pos.normal_()
        flat = torch.zeros(1, 33, 17)
        assert not torch.allclose(enc(flat)[0, 0], enc(flat)[0, 22])
        assert torch.allclose(old.estimator.map_encoder(flat)[0, 22], old.estimator.map_encoder(flat)[0, 23])


def test_cached_depth_features_equal_running_the_cnn_on_every_frame():
    from sparsewalk.algo.paper_ppo import PaperPPO

    pol = make_policy()
    T, N = 5, 2
    st = _storage(T, N, torch.zeros(T, N))
    # frames only change where new_frame says so
    for t in range(1, T):
        keep = ~st.new_frame[t]
        st.depth[t, keep] = st.depth[t - 1, keep]
    ppo = PaperPPO(pol, get_preset("proposed").ppo, pol.cfg)
    with torch.no_grad():
        cached = ppo.replay(st, torch.arange(N), torch.Generator().manual_seed(0))["mean"]
        h = {k: v.clone() for k, v in st.h0.items()}
        direct = []
        for t in range(T):
            out = pol.step(st.history[t], st.depth[t].float(), h, gt_map=st.critic_obs[t, :, 52:613].view(N, 33, 17),
                           use_gt=st.use_gt[t])
            h = out["state"]
            direct.append(out["mean"])
    torch.testing.assert_close(cached, torch.stack(direct), rtol=1e-5, atol=1e-5)


def test_adasmpl_probability_is_tanh_of_the_coefficient_of_variation():
    from sparsewalk.algo.paper_ppo import AdaSmpl

    a = AdaSmpl(1000, window=8, enabled=True, gen=torch.Generator().manual_seed(0))
    assert a.p == 1.0  # too few episodes yet
    r = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    a.episodes_ended(torch.arange(8), r)
    assert a.p == pytest.approx(math.tanh(r.std().item() / r.mean().item()))
    a.episodes_ended(torch.arange(1000), torch.full((1000,), 5.0))  # window now all equal: CV 0
    assert a.p == 0.0
    a2 = AdaSmpl(4000, window=8, enabled=True, gen=torch.Generator().manual_seed(0))
    a2.episodes_ended(torch.arange(8), r)
    a2.episodes_ended(torch.arange(4000), r.repeat(500))
    assert a2.use_gt.float().mean().item() == pytest.approx(a2.p, abs=0.03)
    off = AdaSmpl(10, 8, enabled=False, gen=torch.Generator())
    assert off.p == 0.0 and not off.use_gt.any()


def test_adasmpl_cap_bounds_p_smpl_and_the_ground_truth_share():
    from sparsewalk.algo.paper_ppo import AdaSmpl

    r = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    capped = AdaSmpl(4000, window=8, enabled=True, gen=torch.Generator().manual_seed(0), max_p=0.2)
    assert capped.p == 0.2  # before the window fills, the cap replaces the paper's 1
    capped.episodes_ended(torch.arange(8), r)
    assert math.tanh(r.std().item() / r.mean().item()) > 0.2 and capped.p == 0.2
    capped.episodes_ended(torch.arange(4000), r.repeat(500))
    assert capped.use_gt.float().mean().item() == pytest.approx(0.2, abs=0.03)
    capped.episodes_ended(torch.arange(4000), torch.full((4000,), 5.0))  # CV 0: below the cap, the paper's p
    assert capped.p == 0.0
    with pytest.raises(ConfigError, match="adasmpl_max_p.*probability"):
        dataclasses.replace(get_preset("proposed").model, adasmpl_max_p=1.5)


def test_paper_configs_are_checked():
    base = get_preset("proposed")
    with pytest.raises(ConfigError, match="privileged_heightmaps"):
        dataclasses.replace(base, env=dataclasses.replace(base.env, privileged_heightmaps=False))
    with pytest.raises(ConfigError, match="depth.enabled"):
        dataclasses.replace(base, env=dataclasses.replace(base.env, depth=dataclasses.replace(base.env.depth,
                                                                                              enabled=False)))


@pytest.fixture
def tiny_paper(tmp_path):
    cfg = get_preset("proposed")
    e = cfg.env
    return dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, nthread=2),
        env=dataclasses.replace(e, num_envs=6, terrain="stepping_stones",
                                curriculum=dataclasses.replace(e.curriculum, variants=1, max_init_level=1)),
        ppo=dataclasses.replace(cfg.ppo, num_steps=6, minibatches=2, epochs=1, actor_hidden=(32,),
                                critic_hidden=(32,)),
        model=dataclasses.replace(cfg.model, adasmpl_window=4),
        train=dataclasses.replace(cfg.train, run_dir=str(tmp_path), max_iterations=2, save_interval=1))


def test_single_stage_training_updates_every_block_and_resumes_exactly(tiny_paper, resume_check):
    def first(a, stats, before):
        for k in ("loss/rough_mse", "loss/refined_l1", "loss/v_mse", "loss/hb_mse", "loss/hf_mse",
                  "loss/next_obs_mse", "loss/kl", "adasmpl/p_smpl"):
            assert k in stats and math.isfinite(stats[k]), k
        for block, mod in a.policy.modules_by_block().items():
            changed = any(not torch.equal(p, before[n]) for n, p in a.policy.named_parameters()
                          if any(p is q for q in mod.parameters()))
            assert changed, f"{block} did not train"

    resume_check(tiny_paper, first)


def test_eval_of_a_paper_checkpoint_reports_mae(tiny_paper, capsys):
    from sparsewalk.cli import main
    from sparsewalk.train.trainer import make_trainer

    t = make_trainer(tiny_paper, quiet=True)
    t.save()
    t.env.close()
    ck = f"{tiny_paper.train.run_dir}/policy.pt"
    assert main(["eval", "--checkpoint", ck, "--terrain", "gaps", "--level", "0", "--robots", "4", "--tiles", "2",
                 "--quiet", "--out", f"{tiny_paper.train.run_dir}/cr"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("success_rate=") and " mae_cm=" in last
    mae = float(last.split("mae_cm=")[1])
    assert mae > 0
    # per tile too (the report's Table 2 is mean ± std over tiles); robots are weighted by their steps
    import json

    row = json.load(open(f"{tiny_paper.train.run_dir}/cr.json"))["results"][0]
    per = [p["mae_cm"] for p in row["per_tile"].values()]
    assert len(per) == 2 and min(per) - 1e-6 <= mae <= max(per) + 1e-6
    # the signed error on footholds cannot exceed the mean absolute error in size
    assert abs(row["bias_foothold_cm"]) <= max(per) + 1e-6
    # per tile too, each no larger than its tile's MAE, and the row's the cell-weighted mean of the tiles'
    tiles = list(row["per_tile"].values())
    assert all(abs(p["bias_foothold_cm"]) <= p["mae_cm"] + 1e-6 for p in tiles)
    assert min(p["bias_foothold_cm"] for p in tiles) - 1e-6 <= row["bias_foothold_cm"] <= \
        max(p["bias_foothold_cm"] for p in tiles) + 1e-6
    assert "Reconstruction bias" in open(f"{tiny_paper.train.run_dir}/cr.md").read()
    assert "mae_exact_cm" not in row  # exact maps: the one MAE is against the terrain already


def test_eval_of_a_student_on_a_pit_view_also_scores_its_map_against_the_exact_terrain(tiny_paper, tmp_path):
    """A student whose maps show every pit at -1.0 is scored against those maps (mae_cm) and against the terrain's
    own heights (mae_exact_cm, the paper's Table 2); the exact sampler reads every pit at its depth."""
    import json

    from sparsewalk.cli import main
    from types import SimpleNamespace

    from sparsewalk.eval.crossing import _exact_view
    from sparsewalk.train.trainer import make_trainer

    e = tiny_paper.env
    cfg = dataclasses.replace(tiny_paper, env=dataclasses.replace(
        e, obs=dataclasses.replace(e.obs, heightmap_floor=-0.42, heightmap_pit_value=-1.0)),
        train=dataclasses.replace(tiny_paper.train, run_dir=str(tmp_path / "pits")))
    t = make_trainer(cfg, quiet=True)
    exact = _exact_view(t.env)
    s = t.env.state
    view, true = t.env.sampler.body_map(t.env.tile, s.base_pos, s.rpy[:, 2]), exact.body_map(
        t.env.tile, s.base_pos, s.rpy[:, 2])
    assert exact.pit_value is None and exact.clip[0] == -1.5
    pit = view == -1.0
    assert pit.any() and (true[pit] < -0.42).all() and torch.equal(view[~pit], true[~pit])
    assert _exact_view(SimpleNamespace(sampler=exact)) is None  # exact maps need no second sampler
    t.save()
    t.env.close()
    out = tmp_path / "cr"
    assert main(["eval", "--checkpoint", f"{cfg.train.run_dir}/policy.pt", "--terrain", "gaps", "--level", "0",
                 "--robots", "4", "--tiles", "1", "--quiet", "--out", str(out)]) == 0
    row = json.load(open(f"{out}.json"))["results"][0]
    assert row["mae_exact_cm"] > 0 and row["mae_cm"] > 0 and row["mae_exact_cm"] != row["mae_cm"]
    assert "(exact terrain" in open(f"{out}.md").read()


def test_map_bias_splits_footholds_from_pits():
    from sparsewalk.eval.crossing import PIT_DROP_M, map_bias_sums

    hb = torch.zeros(2, 4, 3)
    hb[0, :2] = -0.5  # robot 0: two pit rows (6 cells), six foothold cells
    hb[1, 0, 0] = -PIT_DROP_M / 2  # robot 1: a shallow dip is still a foothold
    recon = hb.clone()
    recon[0, :2] += 0.2  # pits read 20 cm too high
    recon[0, 2:] -= 0.05  # footholds 5 cm too low
    recon[1] += 0.01
    b = map_bias_sums(recon, hb)
    assert b["pit_n"].tolist() == [6, 0] and b["foothold_n"].tolist() == [6, 12]
    torch.testing.assert_close(b["pit_sum"] / b["pit_n"].clamp(min=1), torch.tensor([0.2, 0.0]))
    torch.testing.assert_close(b["foothold_sum"] / b["foothold_n"], torch.tensor([-0.05, 0.01]))


def test_info_prints_every_block(capsys):
    from sparsewalk.cli import main

    assert main(["info", "--preset", "proposed"]) == 0
    out = capsys.readouterr().out
    for block in ("T-RCr depth CNN", "T-RCr U-Net refine", "I-E map encoder", "I-E fusion", "actor MLP"):
        assert block in out
    assert int(out.strip().splitlines()[-1].split("=")[1]) > 1_000_000


def _saved_student_and_teacher(tiny_paper, tmp_path):
    """A tiny depth student saved as its run's policy.pt and an (untrained) hmap_gt teacher beside it, for the
    teacher-actor diagnostic's tests: (student checkpoint, student, its config, teacher path, teacher)."""
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.train.trainer import make_trainer

    t = make_trainer(tiny_paper, quiet=True)
    t.save()
    t.env.close()
    ck = f"{tiny_paper.train.run_dir}/policy.pt"
    teacher_path, teacher = _teacher_checkpoint(tiny_paper, tmp_path)
    student, cfg, _ = load_policy(ck)
    return ck, student, cfg, teacher_path, teacher


def _teacher_checkpoint(tiny_paper, tmp_path):
    """An (untrained) hmap_gt MLP policy with the tiny config's sizes, saved as a slim checkpoint."""
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.env.observations import obs_dims
    from sparsewalk.train import checkpoint as ckpt

    t = get_preset("hmap_gt")
    t = dataclasses.replace(t, env=dataclasses.replace(t.env, terrain="stepping_stones"),
                            ppo=dataclasses.replace(t.ppo, actor_hidden=(32,), critic_hidden=(32,)))
    a, c = obs_dims(t.env)
    torch.manual_seed(3)
    pol = ActorCritic(a, c, 12, (32,), (32,), 0.5, True)
    with torch.no_grad():
        pol.actor_norm.update(torch.randn(64, a))
        pol.critic_norm.update(torch.randn(64, c))
    path = tmp_path / "teacher.pt"
    ckpt.save(path, {"config": t.to_dict(), "iteration": 0, "env_steps": 0, "wall_time": 0.0,
                     "policy": pol.state_dict()})
    return path, pol


def test_distillation_from_an_hmap_gt_teacher(tiny_paper, tmp_path):
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.train.trainer import make_trainer

    path, teacher = _teacher_checkpoint(tiny_paper, tmp_path)
    cfg = dataclasses.replace(tiny_paper, train=dataclasses.replace(tiny_paper.train, teacher=str(path),
                                                                    teacher_mix=(1.0, 0.0), teacher_mix_iterations=2))
    assert cfg.train.teacher_probability(0) == 1.0 and cfg.train.teacher_probability(1) == 0.5
    assert cfg.train.teacher_probability(5) == 0.0
    tr = make_trainer(cfg, quiet=True)
    # the critic, its normaliser, the action std and the o_t normaliser start from the teacher's
    torch.testing.assert_close(tr.policy.critic[0].weight, teacher.critic[0].weight)
    torch.testing.assert_close(tr.policy.log_std, teacher.log_std)
    torch.testing.assert_close(tr.policy.prop_norm.mean, teacher.actor_norm.mean[:450])
    hist, crit = tr.obs["policy"], tr.obs["critic"]
    expect = teacher.action_mean(teacher_input(hist, crit))
    stats = tr.train_iteration()
    st = tr.storage
    # iteration 0 acts with the teacher everywhere, and the recorded targets are its action means
    torch.testing.assert_close(st.teacher_mu[0], expect)
    torch.testing.assert_close(st.actions, st.teacher_mu)
    assert stats["distill/teacher_p"] == 1.0
    assert "loss/action_mse" in stats and math.isfinite(stats["loss/action_mse"])
    assert "loss/surrogate" not in stats and "loss/refined_l1" in stats
    # at iteration 2 the mix is 0: the student acts with its own mean
    tr.train_iteration()
    tr.train_iteration()
    torch.testing.assert_close(st.actions, st.mu)
    # continuing the distillation from that student keeps its own critic and normaliser, not the teacher's
    with torch.no_grad():
        tr.policy.critic[0].weight.add_(1.0)
    saved = tr.save()
    tr.env.close()
    more = make_trainer(dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, init_from=str(saved), run_dir=str(tmp_path / "more"))), quiet=True)
    torch.testing.assert_close(more.policy.critic[0].weight, tr.policy.critic[0].weight)
    torch.testing.assert_close(more.policy.prop_norm.mean, tr.policy.prop_norm.mean)
    more.env.close()


def test_kickstarting_keeps_ppo_on_the_students_samples_and_adds_the_weighted_action_mse(tiny_paper, tmp_path):
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.train.trainer import make_trainer

    path, teacher = _teacher_checkpoint(tiny_paper, tmp_path)
    tc = tiny_paper.train
    with pytest.raises(ConfigError, match=r"TrainConfig.teacher_mix.*--train.teacher-mix 0 0"):
        dataclasses.replace(tiny_paper, train=dataclasses.replace(tc, teacher=str(path), teacher_coef=0.5))
    with pytest.raises(ConfigError, match=r"TrainConfig.teacher_coef.*without --train.teacher"):
        dataclasses.replace(tiny_paper, train=dataclasses.replace(tc, teacher_coef=0.5, teacher_mix=(0.0, 0.0)))
    with pytest.raises(ConfigError, match=r"TrainConfig.teacher_coef.*>= 0"):
        dataclasses.replace(tiny_paper, train=dataclasses.replace(tc, teacher=str(path), teacher_coef=-1.0,
                                                                  teacher_mix=(0.0, 0.0)))
    cfg = dataclasses.replace(tiny_paper, train=dataclasses.replace(tc, teacher=str(path), teacher_coef=0.5,
                                                                    teacher_mix=(0.0, 0.0)))
    tr = make_trainer(cfg, quiet=True)
    expect = teacher.action_mean(teacher_input(tr.obs["policy"], tr.obs["critic"]))
    stats = tr.train_iteration()
    st = tr.storage
    # the teacher labels every step but never acts: the actions are the student's own samples, not its mean
    torch.testing.assert_close(st.teacher_mu[0], expect)
    assert not torch.allclose(st.actions, st.teacher_mu) and not torch.allclose(st.actions, st.mu)
    assert "distill/teacher_p" not in stats
    # PPO's surrogate and entropy are optimised, and the action MSE is logged beside them
    assert {"loss/surrogate", "loss/entropy", "loss/action_mse", "loss/refined_l1"} <= set(stats)
    # the minibatch loss is PPO's plus the estimator's plus 0.5 x the action MSE
    gen = torch.Generator().manual_seed(0)
    envs = torch.arange(st.N)
    L = tr.ppo.losses(st, envs, gen)
    gen.manual_seed(0)
    tr.ppo.teacher_coef = 0.0
    plain = tr.ppo.losses(st, envs, gen)
    assert "action_mse" not in plain
    torch.testing.assert_close(L["total"] - plain["total"], 0.5 * L["action_mse"])
    # the same on the actor-only minibatches (--model.joint-minibatches)
    tr.ppo.teacher_coef = 0.5
    A = tr.ppo.actor_losses(st, envs)
    torch.testing.assert_close(A["total"] - A["ppo"], 0.5 * A["action_mse"])
    tr.save()
    tr.env.close()
    # a resume may swap the labeller (--train.resume-changes train.teacher), and only when asked to
    from sparsewalk.train import checkpoint as ckpt

    other = ckpt.load(path)
    other["policy"] = {k: v + 0.1 if k.startswith("actor.") else v for k, v in other["policy"].items()}
    path2 = tmp_path / "teacher2.pt"
    ckpt.save(path2, {k: v for k, v in other.items() if k != "format"})
    swapped = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, teacher=str(path2), max_iterations=3))
    with pytest.raises(ckpt.CheckpointError, match="train.teacher"):
        make_trainer(swapped, resume=True, quiet=True)
    b = make_trainer(dataclasses.replace(swapped, train=dataclasses.replace(
        swapped.train, resume_changes=("train.teacher",))), resume=True, quiet=True)
    x = teacher_input(b.obs["policy"], b.obs["critic"])
    assert b.iteration == 1 and not torch.allclose(b.teacher.action_mean(x), teacher.action_mean(x))
    teacher.load_state_dict(other["policy"])
    torch.testing.assert_close(b.teacher.action_mean(x), teacher.action_mean(x))
    b.env.close()


def test_distillation_refuses_a_teacher_without_ground_truth_maps(tiny_paper, tmp_path):
    from sparsewalk.train.checkpoint import CheckpointError
    from sparsewalk.train.trainer import make_trainer

    with pytest.raises(CheckpointError, match="not an MLP policy over the ground-truth maps"):
        make_trainer(dataclasses.replace(tiny_paper, train=dataclasses.replace(
            tiny_paper.train, teacher=str(Path(__file__).parents[1] / "checkpoints/flat_blind/policy.pt"))), quiet=True)
    with pytest.raises(ConfigError, match="TrainConfig.teacher"):
        flat = get_preset("flat_blind")
        dataclasses.replace(flat, train=dataclasses.replace(flat.train, teacher="x.pt"))


def test_distillation_refuses_a_teacher_whose_maps_floor_elsewhere(tiny_paper, tmp_path):
    from sparsewalk.config.schema import resume_accepts
    from sparsewalk.train.checkpoint import CheckpointError
    from sparsewalk.train.trainer import make_trainer

    path, _ = _teacher_checkpoint(tiny_paper, tmp_path)
    e = tiny_paper.env
    cfg = dataclasses.replace(tiny_paper, train=dataclasses.replace(tiny_paper.train, teacher=str(path)),
                              env=dataclasses.replace(e, obs=dataclasses.replace(e.obs, heightmap_floor=-0.42)))
    with pytest.raises(CheckpointError, match=r"floor is -1.5 m .* floor at -0.42 m.*--env.obs.heightmap-floor -1.5"):
        make_trainer(cfg, quiet=True)
    # a teacher whose cells below the floor read a pit value, and a student whose maps only clip there
    from sparsewalk.train import checkpoint as ckpt

    payload = ckpt.load(path)
    obs = payload["config"]["env"]["obs"]
    obs.update(heightmap_floor=-0.42, heightmap_pit_value=-1.0)
    snapped = tmp_path / "snapped.pt"
    ckpt.save(snapped, {k: v for k, v in payload.items() if k not in ("format", "config_obj")})
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, teacher=str(snapped)))
    with pytest.raises(CheckpointError, match=r"read -1.0 \(env.obs.heightmap_floor, env.obs.heightmap_pit_value\)"
                                              r".*read None there.*pit-value -1.0.*lower than -0.42 m"):
        make_trainer(cfg, quiet=True)
    # a campaign may raise the floor of a running teacher on --resume, by name
    assert resume_accepts("env.obs.heightmap_floor", ("env.obs.heightmap_floor",))
    assert not resume_accepts("env.obs.heightmap_floor", ())


def test_a_student_on_exact_maps_distils_from_a_teacher_that_saw_every_pit_at_one_depth(tiny_paper, tmp_path):
    """A teacher trained with a higher floor and a pit value (the campaign's view) reads the student's exact maps
    through its own view: every value below its floor reads its pit value before its actor sees them; values
    above are untouched. The DAgger labels of an exact-map recording are those actions too."""
    from sparsewalk.algo.paper_ppo import HB_SLICE, teacher_input
    from sparsewalk.sensors.heightmap import coarser_view, view_derivable
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import ViewedTeacher, copy_from_teacher, make_trainer

    path, base = _teacher_checkpoint(tiny_paper, tmp_path)
    payload = ckpt.load(path)
    payload["config"]["env"]["obs"].update(heightmap_floor=-0.42, heightmap_pit_value=-1.0)
    viewed = tmp_path / "viewed.pt"
    ckpt.save(viewed, {k: v for k, v in payload.items() if k not in ("format", "config_obj")})
    cfg = dataclasses.replace(tiny_paper, train=dataclasses.replace(tiny_paper.train, teacher=str(viewed)))
    assert (cfg.env.obs.heightmap_floor, cfg.env.obs.heightmap_pit_value) == (-1.5, None)
    tr = make_trainer(cfg, quiet=True)
    t = tr.teacher
    assert isinstance(t, ViewedTeacher) and (t.floor, t.pit_value) == (-0.42, -1.0)
    obs = tr.env.reset()
    hist, crit = obs["policy"], obs["critic"].clone()
    crit[:, HB_SLICE.start:HB_SLICE.start + 40] = torch.linspace(-1.2, 0.2, 40)  # pits 0.3-0.9 m below and tops
    x = teacher_input(hist, crit)
    h = hist.shape[-1]
    maps = x[:, h:]
    seen = torch.where(maps < -0.42, torch.full_like(maps, -1.0), maps)
    assert (maps < -0.42).any() and (maps >= -0.42).any()
    assert torch.equal(coarser_view(maps, -0.42, -1.0), seen)
    torch.testing.assert_close(t.action_mean(x), base.action_mean(torch.cat([hist, seen], -1)))
    assert not torch.allclose(t.action_mean(x), base.action_mean(x))
    # the critic, std and o_t normaliser come from the teacher itself
    assert "prop_norm.mean" in copy_from_teacher(tr.policy, t)
    # which views follow from which: a finer floor, or the same view; never a coarser one
    assert view_derivable(-1.5, None, -0.42, -1.0) and view_derivable(-0.42, -1.0, -0.42, -1.0)
    assert view_derivable(-0.6, -1.2, -0.42, None)
    assert not view_derivable(-0.42, None, -0.42, -1.0) and not view_derivable(-0.42, -1.0, -1.5, None)


def test_gt_map_eval_diagnostic_feeds_the_estimator_the_ground_truth():
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.algo.paper_ppo import targets_from_critic
    from sparsewalk.eval.policy_io import deterministic_actor

    pol = make_policy().eval()
    B = 3
    obs = {"policy": torch.randn(B, 450), "critic": torch.randn(B, 713), "depth": torch.rand(B, 2, 58, 87) - 0.5}
    gt = targets_from_critic(obs["critic"])["hb"]
    with torch.no_grad():
        want = pol.step(obs["policy"], obs["depth"], pol.initial_state(B), gt_map=gt,
                        use_gt=torch.ones(B, dtype=torch.bool))
        own = pol.step(obs["policy"], obs["depth"], pol.initial_state(B))
    diag = deterministic_actor(pol, gt_map=True)
    torch.testing.assert_close(diag(obs), want["mean"])
    torch.testing.assert_close(diag.last_map, own["refined"])  # the reconstruction is still what is scored
    torch.testing.assert_close(deterministic_actor(pol)(obs), own["mean"])
    assert not torch.allclose(want["mean"], own["mean"])
    with pytest.raises(ValueError, match="terrain reconstructor"):
        deterministic_actor(ActorCritic(450, 713, 12, (32,), (32,), 1.0, True), gt_map=True)


def test_average_command_takes_the_mean_of_the_weights(tiny_paper, tmp_path, capsys):
    from sparsewalk.cli import main
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import make_trainer

    t = make_trainer(tiny_paper, quiet=True)
    t.save()
    t.env.close()
    a = f"{tiny_paper.train.run_dir}/policy.pt"
    pa = ckpt.load(a)
    shifted = {**pa, "iteration": pa["iteration"] + 5,
               "policy": {k: v + 1.0 if torch.is_floating_point(v) else v for k, v in pa["policy"].items()}}
    b = tmp_path / "b.pt"
    ckpt.save(b, {k: v for k, v in shifted.items() if k != "format"})
    out = tmp_path / "avg.pt"
    assert main(["average", "--checkpoints", a, str(b), "--out", str(out)]) == 0
    avg = ckpt.load(out)
    for k, v in pa["policy"].items():
        if torch.is_floating_point(v):
            torch.testing.assert_close(avg["policy"][k], v + 0.5, msg=k)
    assert [x["iteration"] for x in avg["averaged_from"]] == [pa["iteration"], pa["iteration"] + 5]
    assert main(["eval", "--checkpoint", str(out), "--terrain", "gaps", "--level", "0", "--robots", "2",
                 "--tiles", "1", "--quiet", "--out", str(tmp_path / "cr")]) == 0
    other = {**pa, "config": {**pa["config"], "preset": "no_refine"}}
    c = tmp_path / "c.pt"
    ckpt.save(c, {k: v for k, v in other.items() if k != "format"})
    capsys.readouterr()
    assert main(["average", "--checkpoints", a, str(c), "--out", str(tmp_path / "x.pt")]) == 2
    err = capsys.readouterr().err
    assert "'no_refine'" in err and "'proposed'" in err
    assert main(["average", "--checkpoints", a, "--out", str(tmp_path / "y.pt")]) == 2
    assert "at least 2" in capsys.readouterr().err
    cf = pa["config"]
    raised = {**pa, "config": {**cf, "env": {**cf["env"], "obs": {**cf["env"]["obs"], "heightmap_floor": -0.42}}}}
    d = tmp_path / "d.pt"
    ckpt.save(d, {k: v for k, v in raised.items() if k != "format"})
    assert main(["average", "--checkpoints", a, str(d), "--out", str(tmp_path / "z.pt")]) == 2
    err = capsys.readouterr().err
    assert "(-0.42, None)" in err and "(-1.5, None)" in err and "heightmap_pit_value" in err


def test_resume_onto_another_tile_pool_restarts_the_recurrent_states_and_keeps_adasmpl(tiny_paper):
    from sparsewalk.train.trainer import make_trainer

    a = make_trainer(tiny_paper, quiet=True)
    a.train_iteration()
    a.save()
    saved_ada = {k: v.clone() if torch.is_tensor(v) else v for k, v in a.adasmpl.state_dict().items()}
    assert any(float(h.abs().sum()) > 0 for h in a.hidden.values())  # the episodes under way have a memory
    a.env.close()
    e = tiny_paper.env
    more = dataclasses.replace(tiny_paper, env=dataclasses.replace(
        e, curriculum=dataclasses.replace(e.curriculum, variants=2)), train=dataclasses.replace(
        tiny_paper.train, resume_changes=("env.curriculum.variants",), max_iterations=3))
    b = make_trainer(more, resume=True, quiet=True)
    assert len(b.env.pool) == 2 * 10 and b.iteration == 1
    fresh = b.policy.initial_state(b.env.num_envs)
    for k, h in b.hidden.items():  # the new episodes start with fresh recurrent states ...
        torch.testing.assert_close(h, fresh[k])
    for k, v in b.adasmpl.state_dict().items():  # ... and AdaSmpl's reward statistics carry over
        if torch.is_tensor(v):
            torch.testing.assert_close(v, saved_ada[k])
        else:
            assert v == saved_ada[k]
    stats = b.train_iteration()
    assert math.isfinite(stats["loss/refined_l1"])
    b.env.close()


def test_sample_share_replays_a_fresh_random_subset_of_the_envs_each_epoch():
    """ppo.sample_share = 0.5: every epoch replays half of the rollout's envs, split into the minibatches, no env
    twice within an epoch, and a new half in the next; 1 (the default) replays every env once per epoch."""
    import dataclasses

    from sparsewalk.algo.paper_ppo import PaperPPO

    pol = make_policy()
    T, N = 3, 8
    st, _ = _rollout(T, N, seed=3)
    for share, per in ((1.0, 4), (0.5, 2)):
        cfg = dataclasses.replace(get_preset("proposed").ppo, epochs=3, minibatches=2, sample_share=share)
        ppo = PaperPPO(pol, cfg, pol.cfg)
        seen = []
        fn = ppo.losses
        ppo.losses = lambda s, envs, gen, _fn=fn: (seen.append(envs.tolist()), _fn(s, envs, gen))[1]
        ppo._step = lambda total: None  # the envs replayed are the point here, not the step
        ppo.update(st, torch.Generator().manual_seed(4))
        assert len(seen) == 6 and all(len(e) == per for e in seen)
        epochs = [seen[0] + seen[1], seen[2] + seen[3], seen[4] + seen[5]]
        assert all(len(set(e)) == 2 * per for e in epochs)  # no env twice in an epoch
        if share == 1.0:
            assert all(sorted(e) == list(range(N)) for e in epochs)
        else:
            assert len({tuple(sorted(e)) for e in epochs}) > 1  # a fresh half each epoch


def test_sample_share_is_validated_and_the_rsl_rl_runner_refuses_a_share():
    from sparsewalk.config import ConfigError, PPOConfig

    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ConfigError, match=r"PPOConfig.sample_share=.*allowed a share in \(0, 1\]"):
            PPOConfig(sample_share=bad)
    from sparsewalk.integrations.rsl_rl import runner_config

    cfg = get_preset("hmap_gt")
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, sample_share=0.5))
    with pytest.raises(ConfigError, match="rsl_rl's PPO uses every sample"):
        runner_config(cfg)


def test_the_distillation_bench_gives_the_student_the_teachers_view_of_the_pits(tiny_paper, tmp_path):
    from sparsewalk.cli import _with_teacher_map_view
    from sparsewalk.train import checkpoint as ckpt

    path, _ = _teacher_checkpoint(tiny_paper, tmp_path)
    assert _with_teacher_map_view(tiny_paper, str(path)) is tiny_paper  # the same view: unchanged
    payload = ckpt.load(path)
    payload["config"]["env"]["obs"].update(heightmap_floor=-0.42, heightmap_pit_value=-1.0)
    snapped = tmp_path / "snapped.pt"
    ckpt.save(snapped, {k: v for k, v in payload.items() if k not in ("format", "config_obj")})
    cfg = _with_teacher_map_view(tiny_paper, str(snapped))
    assert (cfg.env.obs.heightmap_floor, cfg.env.obs.heightmap_pit_value) == (-0.42, -1.0)
    assert cfg.env.obs.history == tiny_paper.env.obs.history and cfg.model == tiny_paper.model


def test_trcr_lr_gives_the_reconstructor_a_fixed_rate_and_a_resume_regroups_the_optimiser(tiny_paper):
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import make_trainer

    with pytest.raises(ConfigError, match=r"ModelConfig.trcr_lr.*>= 0"):
        dataclasses.replace(tiny_paper, model=dataclasses.replace(tiny_paper.model, trcr_lr=-1e-4))
    gt = get_preset("hmap_gt")  # an MLP policy over the true maps: no T-RCr to give a rate to
    with pytest.raises(ConfigError, match=r"ModelConfig.trcr_lr.*map-source reconstruction"):
        dataclasses.replace(gt, model=dataclasses.replace(gt.model, trcr_lr=1e-4))
    # one group at PPO's rate (the paper), trained and saved
    a = make_trainer(tiny_paper, quiet=True)
    assert len(a.ppo.optimizer.param_groups) == 1
    a.train_iteration()
    a.save()
    a.env.close()
    moments = {n: a.ppo.optimizer.state[p]["exp_avg"].clone() for n, p in a.policy.named_parameters()
               if p in a.ppo.optimizer.state}
    cfg = dataclasses.replace(tiny_paper, model=dataclasses.replace(tiny_paper.model, trcr_lr=3e-4),
                              train=dataclasses.replace(tiny_paper.train, max_iterations=3))
    with pytest.raises(ckpt.CheckpointError, match="model.trcr_lr"):
        make_trainer(cfg, resume=True, quiet=True)
    b = make_trainer(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, resume_changes=("model.trcr_lr",))),
                     resume=True, quiet=True)
    groups = b.ppo.optimizer.param_groups
    trcr = {id(p) for p in b.policy.trcr.parameters()}
    assert len(groups) == 2 and {id(p) for p in groups[1]["params"]} == trcr
    assert not trcr & {id(p) for p in groups[0]["params"]}
    # every parameter keeps its Adam moments across the regrouping
    for n, p in b.policy.named_parameters():
        if n in moments:
            torch.testing.assert_close(b.ppo.optimizer.state[p]["exp_avg"], moments[n])
    # PPO's adaptive rate moves the first group only; T-RCr keeps its fixed rate
    b.ppo.learning_rate = 1e-3
    b.ppo.adapt_learning_rate(torch.tensor(1.0))  # far above the desired KL: PPO's rate falls
    assert groups[0]["lr"] == pytest.approx(1e-3 / 1.5) and groups[1]["lr"] == pytest.approx(3e-4)
    before = {n: p.detach().clone() for n, p in b.policy.trcr.named_parameters()}
    b.train_iteration()
    assert groups[1]["lr"] == pytest.approx(3e-4)
    assert any(not torch.equal(p, before[n]) for n, p in b.policy.trcr.named_parameters())
    b.save()
    b.env.close()
    # and back to one group: the state maps back by name
    c = make_trainer(dataclasses.replace(tiny_paper, train=dataclasses.replace(
        tiny_paper.train, max_iterations=3, resume_changes=("model.trcr_lr",))), resume=True, quiet=True)
    assert len(c.ppo.optimizer.param_groups) == 1 and c.iteration == 2
    for n, p in c.policy.named_parameters():
        q = dict(b.policy.named_parameters())[n]
        if q in b.ppo.optimizer.state:
            torch.testing.assert_close(c.ppo.optimizer.state[p]["exp_avg_sq"], b.ppo.optimizer.state[q]["exp_avg_sq"])
    c.env.close()


def test_foot_patches_read_a_linear_map_exactly_and_its_border_beyond_it():
    from sparsewalk.eval.policy_io import foot_patches
    from sparsewalk.sensors.heightmap import body_points, foot_points

    pts = body_points().view(33, 17, 2)
    hb = (0.3 * pts[..., 0] - 0.7 * pts[..., 1] + 0.1)[None].repeat(2, 1, 1)
    feet = torch.tensor([[[0.2, 0.13], [0.21, -0.12], [-0.23, 0.14], [-0.2, -0.16]],
                         [[0.0, 0.0], [0.5, 0.2], [-0.1, 0.02], [1.5, 0.0]]])  # the last foot beyond the map
    p = feet[:, :, None] + foot_points()
    want = 0.3 * p[..., 0].clamp(max=1.1) - 0.7 * p[..., 1] + 0.1
    torch.testing.assert_close(foot_patches(hb, feet).view(2, 4, 25), want, atol=1e-5, rtol=0)


def test_teacher_actor_diagnostic_acts_with_the_teacher_on_the_students_map(tiny_paper, tmp_path, capsys):
    """``eval --teacher-actor``: the teacher's actor acts on the student's reconstruction (H^b as reconstructed,
    H^f read off it at the feet); the report says so; a student without T-RCr, a teacher that is not an
    ``hmap_gt`` policy and the two diagnostics at once are refused, each naming what is allowed."""
    import json

    from sparsewalk.cli import main
    from sparsewalk.eval.crossing import crossing_config
    from sparsewalk.eval.policy_io import foot_patches, graft_actor
    from sparsewalk.env import LocomotionEnv

    ck, student, cfg, teacher_path, teacher = _saved_student_and_teacher(tiny_paper, tmp_path)
    act = graft_actor(student, cfg, str(teacher_path))
    env = LocomotionEnv(crossing_config(cfg, "gaps", 0, 3, 1, 0.8), seed=2)
    act.bind(env)
    obs = env.reset()
    for _ in range(3):  # a few steps in, the recurrent state and the feet have moved
        obs = env.step(act(obs)).obs
    state = {k: v.clone() for k, v in act.state.items()}
    a = act(obs)
    with torch.no_grad():
        recon = student.step(obs["policy"], obs["depth"], state)["refined"]
        s = env.state
        rel = s.foot_pos[..., :2] - s.base_pos[:, None, :2]
        c, sn = torch.cos(s.rpy[:, 2])[:, None], torch.sin(s.rpy[:, 2])[:, None]
        feet = torch.stack([c * rel[..., 0] + sn * rel[..., 1], -sn * rel[..., 0] + c * rel[..., 1]], -1)
        want = teacher.action_mean(torch.cat([obs["policy"], recon.reshape(3, -1),
                                              foot_patches(recon, feet).reshape(3, -1)], -1))
    torch.testing.assert_close(a, want)
    torch.testing.assert_close(act.last_map, recon)
    env.close()

    out = tmp_path / "graft"
    assert main(["eval", "--checkpoint", ck, "--teacher-actor", str(teacher_path), "--terrain", "gaps", "--level",
                 "0", "--robots", "2", "--tiles", "1", "--quiet", "--out", str(out)]) == 0
    row = json.loads((tmp_path / "graft.json").read_text())["results"][0]
    assert row["teacher_actor"] == str(teacher_path) and row["mae_cm"] > 0
    assert "--teacher-actor" in (tmp_path / "graft.md").read_text()
    capsys.readouterr()
    assert main(["eval", "--checkpoint", ck, "--teacher-actor", ck, "--terrain", "gaps", "--level", "0",
                 "--robots", "2", "--tiles", "1", "--quiet"]) == 2
    assert "allowed a checkpoint of preset 'hmap_gt'" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(teacher_path), "--teacher-actor", str(teacher_path), "--terrain",
                 "gaps", "--level", "0", "--robots", "2", "--tiles", "1", "--quiet"]) == 2
    assert "needs a student with a terrain reconstructor" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", ck, "--teacher-actor", str(teacher_path), "--gt-map", "--terrain", "gaps",
                 "--quiet"]) == 2
    assert "allowed one of them" in capsys.readouterr().err


def test_a_pair_floor_shows_every_reconstructed_cell_below_it_as_the_teachers_pit(tiny_paper, tmp_path, capsys):
    """``graft_actor(..., floor=F)`` / ``eval --teacher-actor-floor F``: the teacher's actor sees the reconstruction
    with every cell below F at the teacher's lowest map value (here the shared floor, the teacher reading pits at
    their depth), H^f read off that map; a floor below the teacher's own or above 0, and the option without
    --teacher-actor, are refused, each naming what is allowed."""
    import json

    from sparsewalk.cli import main
    from sparsewalk.config import ConfigError
    from sparsewalk.eval.crossing import crossing_config
    from sparsewalk.eval.policy_io import foot_patches, graft_actor
    from sparsewalk.env import LocomotionEnv

    ck, student, cfg, teacher_path, teacher = _saved_student_and_teacher(tiny_paper, tmp_path)
    own = cfg.env.obs.heightmap_floor
    plain, floored = graft_actor(student, cfg, str(teacher_path)), graft_actor(student, cfg, teacher, floor=-0.3)
    env = LocomotionEnv(crossing_config(cfg, "gaps", 0, 3, 1, 0.8), seed=2)
    for act in (plain, floored):
        act.bind(env)
    obs = env.reset()
    a = floored(obs)
    hb, hf = floored.maps(obs)
    n = hb.shape[0]
    torch.testing.assert_close(a, teacher.action_mean(torch.cat([obs["policy"], hb.reshape(n, -1),
                                                                 hf.reshape(n, -1)], -1)))
    torch.testing.assert_close(plain(obs), plain.teacher.action_mean(torch.cat(
        [obs["policy"], plain.last_map.reshape(n, -1), foot_patches(plain.last_map, plain.feet()).reshape(n, -1)],
        -1)))
    # an untrained T-RCr reads no pit: a map across the floor shows what the floor changes
    floored.last_map = torch.linspace(-1.0, 0.2, hb.numel()).view_as(hb)
    want = torch.where(floored.last_map < -0.3, torch.full_like(hb, own), floored.last_map)
    hb, hf = floored.maps(obs)
    torch.testing.assert_close(hb, want)
    torch.testing.assert_close(hf, foot_patches(want, floored.feet()))
    assert bool((hb == own).any()) and bool((hb > -0.3).any())
    env.close()
    for bad in (own - 0.1, 0.0):
        with pytest.raises(ConfigError, match="allowed from the teacher's own floor"):
            graft_actor(student, cfg, teacher, floor=bad)
    out = tmp_path / "floor"
    assert main(["eval", "--checkpoint", ck, "--teacher-actor", str(teacher_path), "--teacher-actor-floor", "-0.3",
                 "--terrain", "gaps", "--level", "0", "--robots", "2", "--tiles", "1", "--quiet", "--out",
                 str(out)]) == 0
    assert json.loads((tmp_path / "floor.json").read_text())["results"][0]["teacher_actor_floor"] == -0.3
    capsys.readouterr()
    assert main(["eval", "--checkpoint", ck, "--teacher-actor-floor", "-0.3", "--terrain", "gaps", "--quiet"]) == 2
    assert "allowed it with --teacher-actor" in capsys.readouterr().err


def test_map_band_swap_puts_the_exact_map_in_the_named_bands_only(tiny_paper, tmp_path, load_script):
    """``scripts/map_band_swap.py``: the bands split H^b's 33 rows without overlap; an arm's H^b is exact in its
    bands and the reconstruction elsewhere ('none' the plain diagnostic, 'all' wholly exact), 'hf' swaps only H^f,
    'cut:far+exact' repeats the exact row at x = 0.8 m over the far band; an unknown band is refused."""
    from sparsewalk.algo.paper_ppo import targets_from_critic
    from sparsewalk.eval.crossing import crossing_config
    from sparsewalk.eval.policy_io import foot_patches, graft_actor
    from sparsewalk.env import LocomotionEnv

    mbs = load_script("map_band_swap")
    parts = [mbs.band_rows(b) for b in ("behind", "under", "mid", "far")]
    assert int(sum(r.long() for r in parts).max()) == 1 and bool(sum(r.long() for r in parts).min() == 1)
    assert torch.equal(mbs.band_rows("near"), parts[0] | parts[1]) and int(parts[3].sum()) == 6  # x 0.85-1.1 m
    with pytest.raises(SystemExit, match="unknown band"):
        mbs.band_rows("sideways")
    _, student, cfg, teacher_path, _ = _saved_student_and_teacher(tiny_paper, tmp_path)
    env = LocomotionEnv(crossing_config(cfg, "gaps", 0, 2, 1, 0.8), seed=2)
    obs = env.reset()
    got = {}
    base = graft_actor(student, cfg, str(teacher_path))
    for arm in ("none", "all", "far", "hf", "cut:far+exact"):
        act = mbs.swap_actor(base, arm)
        act.bind(env)
        act(obs)
        got[arm] = act.maps(obs)
    env.close()
    tg = targets_from_critic(obs["critic"])
    gt, rc = tg["hb"], got["none"][0]
    far = mbs.band_rows("far")
    torch.testing.assert_close(got["all"][0], gt)
    torch.testing.assert_close(got["far"][0][:, far], gt[:, far])
    torch.testing.assert_close(got["far"][0][:, ~far], rc[:, ~far])
    torch.testing.assert_close(got["hf"][0], rc)
    torch.testing.assert_close(got["hf"][1].reshape(2, -1), tg["hf"])
    torch.testing.assert_close(got["none"][1], foot_patches(rc, act.feet()))
    cut = got["cut:far+exact"][0]
    torch.testing.assert_close(cut[:, ~far], gt[:, ~far])
    torch.testing.assert_close(cut[:, far], gt[:, 26:27].expand(-1, 6, -1))
