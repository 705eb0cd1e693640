"""What the depth student sees and rebuilds on one tile: for moments every EVERY seconds, the latest depth frame
the policy saw (scaled to its own range, so that steps show), the ground-truth body heightmap H^b and the refined
reconstruction (robot at the left, facing right), with the reconstruction's MAE.

    python scripts/student_views.py CHECKPOINT OUT.png [--terrain balance_beams] [--level 0] [--moments 6]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sparsewalk.eval.policy_io import load_policy
from sparsewalk.eval.views import MAP_RANGE, rollout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--terrain", default="balance_beams")
    ap.add_argument("--level", type=int, default=0)
    ap.add_argument("--moments", type=int, default=6)
    ap.add_argument("--every", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    policy, cfg, _ = load_policy(a.checkpoint)
    ms, _ = rollout(policy, cfg, a.terrain, a.level, a.moments * a.every + 0.01, a.every, 0.8, a.seed)
    if not ms:
        raise SystemExit(f"the robot fell before the first moment ({a.every} s)")
    fig, ax = plt.subplots(3, len(ms), figsize=(2.1 * len(ms), 4.6), squeeze=False, layout="constrained")
    for k, m in enumerate(ms):
        d = m.depth
        near = d[d < 0.45]  # the range of what is hit (not the far value), so that steps show
        lo, hi = (np.percentile(near, 1), np.percentile(near, 99)) if near.size else (-0.5, 0.5)
        ax[0, k].imshow(d, cmap="gray", vmin=lo, vmax=hi)
        ax[0, k].set_title(f"t={m.time_s:.1f} s depth", fontsize=7)
        ax[1, k].imshow(m.gt.T, origin="lower", vmin=MAP_RANGE[0], vmax=MAP_RANGE[1], interpolation="nearest")
        ax[1, k].set_title("ground truth H^b", fontsize=7)
        ax[2, k].imshow(m.refined.T, origin="lower", vmin=MAP_RANGE[0], vmax=MAP_RANGE[1], interpolation="nearest")
        ax[2, k].set_title(f"refined, MAE {100 * np.abs(m.refined - m.gt).mean():.1f} cm", fontsize=7)
        for r in range(3):
            ax[r, k].set_xticks([])
            ax[r, k].set_yticks([])
    fig.suptitle(f"{a.checkpoint}: {a.terrain} level {a.level}, seed {a.seed}"
                 + ("" if len(ms) == a.moments else f" (fell after {ms[-1].time_s:.1f} s)"), fontsize=8)
    fig.savefig(a.out, dpi=80)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
