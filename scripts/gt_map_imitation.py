"""How well the depth student's estimator and actor imitate the teacher when fed the ground-truth map: the
offline distillation's losses (`sparsewalk pretrain --stage student`) on a recording with every time line on the
ground-truth H^b and the T-RCr skipped, printing the train losses every 100 Adam steps and the held-out action MSE
(the first 64 held-out time lines, ground-truth map) every ``--eval-every`` steps.

    python scripts/gt_map_imitation.py --student S.pt --recording REC.pt --steps 500 [--no-positions]

Session 21's A/B of the map-token positions (docs/model.md) ran this from `student_bc4.pt` on round 4's recording
(500 steps, lr 3e-4): held-out action MSE 0.1044 with ``--no-positions`` and 0.0974 without it. A diagnostic, not
a training command: ``--out`` writes the result as a slim policy only to look at it.
"""

from __future__ import annotations

import argparse
import math
import time

import torch


def main() -> None:
    from sparsewalk.algo.paper_ppo import PaperPPO
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.pretrain import _chunk_storage, _held_out, _read_recording

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--student", required=True)
    p.add_argument("--recording", required=True)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--action-weight", type=float, default=1.0, help="weight of the action MSE (the others: 1)")
    p.add_argument("--no-positions", action="store_true", help="drop the map tokens' position embedding")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--batch-envs", type=int, default=32)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    pol, cfg, payload = load_policy(a.student)
    payload = {k: v for k, v in payload.items() if k not in ("format", "config_obj")}
    rec = _read_recording(a.recording)
    trcr, pol.trcr = pol.trcr, None  # the ground-truth map only: the reconstructor neither runs nor learns
    if a.no_positions:
        pol.estimator.map_encoder.pos = None
    algo = PaperPPO(pol, cfg.ppo, cfg.model, distill=True)
    params = [q for n, q in pol.named_parameters() if not n.startswith(("critic", "log_std"))]
    opt = torch.optim.Adam(params, lr=a.lr)
    gen = torch.Generator().manual_seed(0)
    train_ids, val_ids = _held_out(rec, 0.1)
    T, chunk, B = rec.dones.shape[0], 24, a.batch_envs

    def losses(envs, state, t0):
        st = _chunk_storage(rec, envs, t0, min(T, t0 + chunk), state, torch.ones(len(envs), dtype=torch.bool))
        st.depth = None
        out = algo.replay(st, torch.arange(len(envs)), gen)
        return algo.supervised_losses(st, torch.arange(len(envs)), out), out["state"]

    @torch.no_grad()
    def held_out() -> float:
        pol.eval()
        ids, total, n = val_ids[:64], 0.0, 0
        state = pol.initial_state(len(ids))
        for t0 in range(0, T, chunk):
            L, state = losses(ids, state, t0)
            total, n = total + float(L["action_mse"]), n + 1
        pol.train()
        return total / n

    print(f"start: held-out action MSE {held_out():.4f}", flush=True)
    pol.train()
    k, t_start, sums = 0, time.perf_counter(), {}
    while k < a.steps:
        perm = train_ids[torch.randperm(len(train_ids), generator=gen)]
        for i in range(0, len(perm) - B + 1, B):
            envs, state = perm[i:i + B], pol.initial_state(B)
            for t0 in range(0, T, chunk):
                rate = a.lr * min(1.0, (k + 1) / 51) * (0.1 + 0.45 * (1 + math.cos(math.pi * k / a.steps)))
                for g in opt.param_groups:
                    g["lr"] = rate
                L, state = losses(envs, state, t0)
                loss = L["aux"] + (a.action_weight - 1.0) * L["action_mse"]
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
                state = {n: v.detach() for n, v in state.items()}
                for n in ("action_mse", "hb_mse", "hf_mse", "v_mse", "next_obs_mse"):
                    sums[n] = sums.get(n, 0.0) + float(L[n].detach())
                k += 1
                if k % 100 == 0:
                    print(f"step {k} ({(time.perf_counter() - t_start) / k:.2f} s/step): "
                          + ", ".join(f"{n} {v / 100:.4f}" for n, v in sums.items()), flush=True)
                    sums = {}
                if k % a.eval_every == 0 or k >= a.steps:
                    print(f"step {k}: held-out action MSE {held_out():.4f}", flush=True)
                if k >= a.steps:
                    break
            if k >= a.steps:
                break
    if a.out:
        pol.trcr = trcr
        ckpt.save(a.out, {**payload, "policy": pol.state_dict()})


if __name__ == "__main__":
    main()
