"""Data-parallel PPO over torch.distributed (gloo, 2 processes on CPU)."""

import dataclasses
import os
import socket

import torch
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, cfg, out_dir: str) -> None:
    import torch.distributed as dist

    from sparsewalk.train.trainer import make_trainer

    os.environ["MASTER_ADDR"], os.environ["MASTER_PORT"] = "127.0.0.1", str(port)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.set_num_threads(1)
    t = make_trainer(cfg, quiet=True)
    t.learn()
    torch.save({"params": t.policy.state_dict(), "tiles": t.env.tile.clone(), "obs": t.obs["policy"].clone()},
               os.path.join(out_dir, f"rank{rank}.pt"))
    t.env.close()
    dist.destroy_process_group()


def test_two_ranks_end_with_identical_parameters_and_the_checkpoint_resumes_on_one(tiny_cfg, tmp_path):
    from sparsewalk.train.trainer import make_trainer

    cfg = dataclasses.replace(tiny_cfg, sim=dataclasses.replace(tiny_cfg.sim, nthread=1),
                              train=dataclasses.replace(tiny_cfg.train, run_dir=str(tmp_path / "run"), max_iterations=2))
    mp.spawn(_worker, args=(2, _free_port(), cfg, str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1))
    for k, v in r0["params"].items():
        torch.testing.assert_close(v, r1["params"][k], rtol=0, atol=0, msg=k)
    assert not torch.equal(r0["obs"], r1["obs"])  # each rank stepped its own envs
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2 and '"world_size": 2' in lines[-1]  # only rank 0 logged
    # a 2-rank checkpoint continues in a single process (fresh envs), from iteration 2
    more = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, max_iterations=3))
    t = make_trainer(more, resume=True, quiet=True)
    assert t.iteration == 2 and t.world_size == 1
    for k, v in t.policy.state_dict().items():
        torch.testing.assert_close(v, r0["params"][k], rtol=0, atol=0, msg=k)
    t.learn()
    assert t.iteration == 3
    t.env.close()
