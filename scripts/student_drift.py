"""Where a distilled depth student drifts from its teacher: one crossing-eval cell, once with the student driving
and once with the teacher driving, printing every ``--every`` steps the MSE between the student's and the teacher's
action means at the same observation, the robots' mean progress past the sparse start, and the robots whose
episode ended (a fall, or the time limit).

    python scripts/student_drift.py --student S.pt --teacher checkpoints/hmap_gt_s19/policy.pt --terrain gaps --level 2

Behaviour cloning that is good on the teacher's states and bad on the student's own is covariate shift: record
with the student driving (`sparsewalk pretrain --driver S.pt --driver-share P`, DAgger; docs/model.md).
"""

from __future__ import annotations

import argparse

import torch


def rollout(student, teacher, cfg, terrain: str, level: int, robots: int, steps: int, every: int,
            teacher_drives: bool, seed: int) -> list[dict]:
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.eval.crossing import crossing_config
    from sparsewalk.eval.policy_io import deterministic_actor

    env = LocomotionEnv(crossing_config(cfg, terrain, level, robots, 2, 0.8), seed=seed)
    act = deterministic_actor(student)
    obs = env.reset()
    start = env.pool.sparse_start[env.tile]
    rows, mse, ended_ids = [], [], []
    with torch.no_grad():
        for t in range(steps):
            a = act(obs)
            ta = teacher.action_mean(teacher_input(obs["policy"], obs["critic"]))
            mse.append(float((a - ta).square().mean()))
            res = env.step(ta if teacher_drives else a)
            ended = res.terminated | res.truncated
            act.done(ended)
            ended_ids += ended.nonzero().squeeze(-1).tolist()
            if (t + 1) % every == 0:
                rows.append({"step": t + 1, "action_mse": sum(mse) / len(mse),
                             "progress_m": float((env.state.base_pos[:, 0] - start).mean()),
                             "ended": sorted(ended_ids)})
                mse, ended_ids = [], []
            obs = res.obs
    env.close()
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--student", required=True)
    p.add_argument("--teacher", default="checkpoints/hmap_gt_s19/policy.pt")
    p.add_argument("--terrain", default="gaps")
    p.add_argument("--level", type=int, default=2)
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    from sparsewalk.env.observations import obs_dims
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.train.trainer import teacher_on_maps

    student, cfg, _ = load_policy(a.student)
    teacher, tcfg, _ = load_policy(a.teacher)  # read with its own view of the pits when the student's is finer
    teacher = teacher_on_maps(teacher, tcfg, cfg, obs_dims(cfg.env)[0], a.teacher)
    for who in ("student", "teacher"):
        print(f"{who} driving ({a.terrain} level {a.level}, {a.robots} robots): step, MSE(student, teacher) over "
              "the last steps, mean progress past the sparse start [m], robots whose episode ended")
        for r in rollout(student, teacher, cfg, a.terrain, a.level, a.robots, a.steps, a.every, who == "teacher",
                         a.seed):
            print(f"  {r['step']:4d}  {r['action_mse']:.3f}  {r['progress_m']:+.2f}  {r['ended']}")


if __name__ == "__main__":
    main()
