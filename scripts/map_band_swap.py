"""Which part of the map a teacher's actor needs right: the teacher-actor diagnostic (`sparsewalk eval
--teacher-actor`, ``GraftActor``) on one crossing cell, with the exact map in some bands of H^b and the student's
reconstruction in the others, one arm per spec, every arm on the same tiles and starts:

    python scripts/map_band_swap.py --checkpoint STUDENT --teacher TEACHER --terrain stepping_stones --level 1 \\
        --arms none all far ahead near hf blur5:far

An arm names the bands of H^b whose cells are exact (joined by '+'): 'behind' (x < 0), 'under' (0 <= x <= 0.4 m),
'mid' (0.4 < x <= 0.8 m), 'far' (x > 0.8 m), and the unions 'near' (x <= 0.4 m), 'ahead' (x > 0.4 m), 'all';
'none' is the plain diagnostic. 'hf' makes H^f exact (with H^b wholly reconstructed). 'blurK:BANDS' makes those
bands the exact map box-blurred over K x K cells. 'cut:far' repeats the row at x = 0.8 m over the far band
(what lies beyond it is not shown), with the exact map elsewhere when followed by '+exact', e.g. 'cut:far+exact'.
Prints one line per arm (success, traversal, the reconstruction's MAE) and with ``--out`` writes them as JSON.

A what-if for choosing the next change (docs/model.md, "Session 39"), not a metric.
"""

from __future__ import annotations

import argparse
import json

import torch

BANDS = {"behind": lambda x: x < 0, "under": lambda x: (x >= 0) & (x <= 0.4 + 1e-6),
         "mid": lambda x: (x > 0.4 + 1e-6) & (x <= 0.8 + 1e-6), "far": lambda x: x > 0.8 + 1e-6}
UNIONS = {"near": ("behind", "under"), "ahead": ("mid", "far"), "all": tuple(BANDS)}


def band_rows(names: str) -> torch.Tensor:
    """(33,) bool: the H^b rows (x from -0.5 to 1.1 m) inside the '+'-joined bands ``names``."""
    from sparsewalk.sensors.heightmap import BODY_SHAPE, BODY_X

    x = torch.linspace(BODY_X[0], BODY_X[1], BODY_SHAPE[0])
    rows = torch.zeros(BODY_SHAPE[0], dtype=torch.bool)
    for name in names.split("+"):
        for b in UNIONS.get(name, (name,)):
            if b not in BANDS:
                raise SystemExit(f"unknown band {b!r}: allowed {', '.join(list(BANDS) + list(UNIONS))}")
            rows |= BANDS[b](x)
    return rows


def box_blur(maps: torch.Tensor, k: int) -> torch.Tensor:
    """(N, R, C) maps averaged over k x k cells (the border repeated)."""
    f = torch.nn.functional
    return f.avg_pool2d(f.pad(maps[:, None], (k // 2,) * 4, mode="replicate"), k, 1)[:, 0]


def swap_actor(base, arm: str):
    """A ``GraftActor`` with the student and teacher of ``base`` (:func:`~sparsewalk.eval.policy_io.graft_actor`)
    whose maps follow the arm spec (see the module doc); the spec is parsed once, not at every step."""
    from sparsewalk.algo.paper_ppo import targets_from_critic
    from sparsewalk.eval.policy_io import GraftActor, foot_patches
    from sparsewalk.sensors.heightmap import BODY_RES, BODY_X

    kind, names, k, source = "bands", arm, 0, "exact"
    if arm in ("none", "hf"):
        kind = arm
    elif arm.startswith("blur"):
        kind = "blur"
        k_text, _, names = arm[4:].partition(":")
        k = int(k_text)
    elif arm.startswith("cut:"):
        kind = "cut"
        names, _, rest = arm[4:].partition("+")
        source = "exact" if rest == "exact" else "reconstruction"
    rows = None if kind in ("none", "hf") else band_rows(names)[None, :, None]
    row_08 = int(round((0.8 - BODY_X[0]) / BODY_RES))  # the row at x = 0.8 m

    class Swapped(GraftActor):
        def maps(self, obs):
            tg = targets_from_critic(obs["critic"])
            rc = hb = self.last_map
            if kind == "hf":
                return hb, tg["hf"].view(-1, 4, 5, 5)
            if kind == "blur":
                hb = torch.where(rows, box_blur(tg["hb"], k), tg["hb"])
            elif kind == "cut":
                src = tg["hb"] if source == "exact" else rc
                hb = torch.where(rows, src[:, row_08:row_08 + 1], src)
            elif kind == "bands":
                hb = torch.where(rows, tg["hb"], rc)
            return hb, foot_patches(hb, self.feet())

    return Swapped(base.policy, base.teacher)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="a depth student (a preset with T-RCr)")
    p.add_argument("--teacher", required=True, help="an hmap_gt checkpoint whose actor acts")
    p.add_argument("--terrain", default="stepping_stones")
    p.add_argument("--level", type=int, default=1)
    p.add_argument("--robots", type=int, default=20)
    p.add_argument("--tiles", type=int, default=2)
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--arms", nargs="+", default=["none", "all", "far", "ahead", "near", "hf"])
    p.add_argument("--out", default=None, help="write the arms' lines as JSON here")
    a = p.parse_args()
    from sparsewalk.eval.crossing import evaluate_crossing
    from sparsewalk.eval.policy_io import graft_actor, load_policy

    torch.set_num_threads(1)
    student, cfg, _ = load_policy(a.checkpoint)
    base = graft_actor(student, cfg, a.teacher)  # the teacher is read once for every arm
    rows = []
    for arm in a.arms:
        r = evaluate_crossing(swap_actor(base, arm), cfg, a.terrain, a.level, robots=a.robots,
                              tiles=a.tiles, seed=a.seed, progress=False)
        rows.append({"arm": arm, "success_rate": r["success_rate"], "traversal_rate": r["traversal_rate"],
                     "mae_cm": r.get("mae_cm")})
        print(f"{arm:16s} success {r['success_rate']:.2f}  traversal {r['traversal_rate']:.3f}  "
              f"MAE {r.get('mae_cm', float('nan')):.2f} cm", flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"checkpoint": a.checkpoint, "teacher": a.teacher, "terrain": a.terrain, "level": a.level,
                       "robots": a.robots, "tiles": a.tiles, "seed": a.seed, "arms": rows}, f, indent=2)


if __name__ == "__main__":
    main()
