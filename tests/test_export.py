"""ONNX export of the deployable graph: names, metadata, parity with torch, and the tick benchmark."""

import numpy as np
import pytest
import torch



def test_paper_graph_matches_torch_and_carries_its_metadata(paper_checkpoint, tmp_path, capsys):
    import onnxruntime as ort

    from sparsewalk.cli import main
    from sparsewalk.deploy.export import max_abs_difference, read_metadata
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.robots import lite3

    out = tmp_path / "policy.onnx"
    assert main(["export", "--checkpoint", paper_checkpoint, "--out", str(out)]) == 0
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["depth", "history", "h_prop", "h_trcr"]
    assert [o.name for o in sess.get_outputs()] == ["joint_targets", "heightmap", "h_prop_out", "h_trcr_out"]
    policy, cfg, _ = load_policy(paper_checkpoint)
    assert max_abs_difference(policy, cfg, out, batch=3, steps=6) <= 1e-4
    meta = read_metadata(out)
    assert meta["joint_names"] == list(lite3.JOINT_NAMES)
    assert meta["default_pose"] == pytest.approx(list(lite3.DEFAULT_POSE))
    assert meta["kp"] == lite3.KP and meta["action_scale"] == lite3.ACTION_SCALE and meta["control_hz"] == 50.0
    assert meta["depth"]["height"] == 58 and meta["depth"]["rate_hz"] == 10.0 and meta["depth"]["near"] == 0.2
    assert len(meta["proprio_scales"]) == 45
    # a zero state and an all-zero input give the default pose plus the scaled action of the torch policy
    feeds = {"depth": np.zeros((1, 2, 58, 87), np.float32), "history": np.zeros((1, 450), np.float32),
             "h_prop": np.zeros((1, 128), np.float32), "h_trcr": np.zeros((1, 128), np.float32)}
    targets = sess.run(["joint_targets"], feeds)[0]
    with torch.no_grad():
        out_t = policy.step(torch.zeros(1, 450), torch.zeros(1, 2, 58, 87), policy.initial_state(1))
    expected = np.asarray(lite3.DEFAULT_POSE) + lite3.ACTION_SCALE * out_t["mean"].numpy()
    np.testing.assert_allclose(targets, expected, atol=1e-4)


def test_mlp_graph_and_bad_export_requests(tiny_run_policy, tmp_path, capsys):
    from sparsewalk.cli import main
    from sparsewalk.deploy.export import max_abs_difference
    from sparsewalk.eval.policy_io import load_policy

    out = tmp_path / "blind.onnx"
    assert main(["export", "--checkpoint", tiny_run_policy, "--out", str(out)]) == 0
    policy, cfg, _ = load_policy(tiny_run_policy)
    assert max_abs_difference(policy, cfg, out) <= 1e-4
    capsys.readouterr()
    assert main(["export", "--checkpoint", tiny_run_policy, "--out", str(tmp_path / "x.pt")]) == 2
    assert "ending in .onnx" in capsys.readouterr().err


def test_bench_policy_prints_the_tick_line(paper_checkpoint, tmp_path, capsys):
    from sparsewalk.cli import main

    out = tmp_path / "p.onnx"
    assert main(["export", "--checkpoint", paper_checkpoint, "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["bench", "policy", "--onnx", str(out), "--ticks", "50"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    med, p99 = (float(x.split("=")[1]) for x in last.split())
    assert last.startswith("median_ms=") and 0 < med <= p99


def test_the_metadata_carries_the_maps_floor_that_the_policy_trained_on():
    import dataclasses

    from sparsewalk.config import get_preset
    from sparsewalk.deploy.export import metadata

    cfg = get_preset("hmap_gt")
    assert metadata(cfg)["heightmaps"]["clip"] == [-1.5, 1.0]
    raised = dataclasses.replace(cfg, env=dataclasses.replace(
        cfg.env, obs=dataclasses.replace(cfg.env.obs, heightmap_floor=-0.42)))
    assert metadata(raised)["heightmaps"]["clip"] == [-0.42, 1.0]  # the runner clips the robot's maps to this
    assert metadata(raised)["heightmaps"]["pit_value"] is None


def test_the_runner_shows_the_robots_maps_as_the_policy_trained_on_them():
    """``map_view``: the metadata's clip, and with a pit value every value below the floor reads it (as
    ``env.obs.heightmap_pit_value`` does in training); applying it twice changes nothing."""
    import dataclasses

    import numpy as np

    from sparsewalk.config import get_preset
    from sparsewalk.deploy.export import metadata
    from sparsewalk.deploy.runner import map_view

    cfg = get_preset("hmap_gt")
    snap = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, obs=dataclasses.replace(
        cfg.env.obs, heightmap_floor=-0.42, heightmap_pit_value=-1.0)))
    hm = metadata(snap)["heightmaps"]
    assert hm["clip"] == [-0.42, 1.0] and hm["pit_value"] == -1.0
    h = np.array([-2.0, -0.6, -0.43, -0.42, -0.3, 0.5, 1.4])
    np.testing.assert_allclose(map_view(h, hm), [-1.0, -1.0, -1.0, -0.42, -0.3, 0.5, 1.0])
    np.testing.assert_allclose(map_view(map_view(h, hm), hm), map_view(h, hm))
    np.testing.assert_allclose(map_view(h, metadata(cfg)["heightmaps"]), [-1.5, -0.6, -0.43, -0.42, -0.3, 0.5, 1.0])
