"""Where on the body map a depth student's T-RCr is wrong: the mean |H^refined - H^b| and the signed error of every
one of the 33 x 17 cells, per terrain type, over the steps of a recording (``sparsewalk pretrain --recording``).

    python scripts/map_error_layout.py --checkpoint STUDENT.pt --recording REC.pt --out PREFIX [--envs 0.25]

Writes PREFIX.png (one row per type: MAE and bias maps, the robot's base at x = 0, ahead to the right) and
PREFIX.json (the figures below), and prints, per type, the MAE over all cells and over the map's bands along x:
behind the base (x < 0, which the forward camera cannot see), under the body (0 <= x < 0.4 m), ahead (0.4-0.8 m)
and far ahead (> 0.8 m, seen at a grazing angle), each with the error on foothold and pit cells apart (a pit cell
lies more than 0.15 m below the highest cell of its map, as in the eval). The recording's envs replay from the start
of their time lines, so the recurrent states are the same as in the recording's own closed loop only for the steps
the student drove; as a map of where the errors are, not their closed-loop size, this is what it is for.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from sparsewalk.eval.crossing import pit_cells
from sparsewalk.eval.policy_io import load_policy
from sparsewalk.sensors.heightmap import BODY_RES, BODY_SHAPE, BODY_X, BODY_Y
from sparsewalk.train.pretrain import _read_recording, refined_maps

BANDS = {"behind (x < 0)": (BODY_X[0], 0.0), "under (0-0.4 m)": (0.0, 0.4), "ahead (0.4-0.8 m)": (0.4, 0.8),
         "far (> 0.8 m)": (0.8, BODY_X[1] + 1e-6)}
"""Bands of the body map along x. Beyond 0.8 m the camera (``DepthConfig``: 0.02 m above a base 0.28 m up, pitched
28.65 deg down) looks at the ground 29 deg or less below the horizon, where a 0.3 m drop hides 0.54 m or more of the
ground behind it: a pit's floor there is in the shadow of the stone before it."""


@torch.no_grad()
def layout(policy, rec, envs: torch.Tensor, chunk: int = 24) -> dict[str, dict[str, torch.Tensor]]:
    """Per type: (33, 17) sums of |error|, of signed error, and counts, over all steps of ``envs``, for all, foothold
    and pit cells."""
    types = sorted({rec.cells[int(c)][0] for c in rec.cell[envs]})
    kind = torch.tensor([types.index(rec.cells[int(c)][0]) for c in rec.cell[envs]])
    acc = {t: {k: torch.zeros(BODY_SHAPE, dtype=torch.float64) for k in
               ("abs", "signed", "n", "abs_foot", "n_foot", "abs_pit", "n_pit")} for t in types}
    for t0, t1, refined in refined_maps(policy, rec, envs, chunk):
        hb = rec.hb[t0:t1, envs].float()
        err = (refined - hb).double()  # (T', B, 33, 17)
        pit = pit_cells(hb)
        for i, t in enumerate(types):
            m = kind == i
            e, p = err[:, m], pit[:, m]
            a = acc[t]
            a["abs"] += e.abs().sum((0, 1))
            a["signed"] += e.sum((0, 1))
            a["n"] += e.shape[0] * e.shape[1]
            a["abs_pit"] += (e.abs() * p).sum((0, 1))
            a["n_pit"] += p.sum((0, 1))
            a["abs_foot"] += (e.abs() * ~p).sum((0, 1))
            a["n_foot"] += (~p).sum((0, 1))
    return acc


def summary(acc: dict) -> dict:
    xs = BODY_X[0] + BODY_RES * torch.arange(BODY_SHAPE[0], dtype=torch.float64)
    out = {}
    for t, a in acc.items():
        row = {"mae_cm": 100 * float(a["abs"].sum() / a["n"].sum())}
        for band, (lo, hi) in BANDS.items():
            m = (xs >= lo) & (xs < hi)
            row[band] = {k: 100 * float(a[f"abs{s}"][m].sum() / a[f"n{s}"][m].sum().clamp(min=1))
                         for k, s in (("all", ""), ("footholds", "_foot"), ("pits", "_pit"))}
            row[band]["share_of_error"] = float(a["abs"][m].sum() / a["abs"].sum())
        out[t] = row
    return out


def plot(acc: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    types = list(acc)
    fig, axes = plt.subplots(len(types), 2, figsize=(9, 1.9 * len(types) + 0.6), squeeze=False)
    ext = (BODY_X[0] - BODY_RES / 2, BODY_X[1] + BODY_RES / 2, BODY_Y[0] - BODY_RES / 2, BODY_Y[1] + BODY_RES / 2)
    vmax = max(float((a["abs"] / a["n"]).max()) for a in acc.values()) * 100
    bmax = max(float((a["signed"] / a["n"]).abs().max()) for a in acc.values()) * 100
    for r, t in enumerate(types):
        a = acc[t]
        for c, (img, cmap, lo, hi, lab) in enumerate((
                (100 * a["abs"] / a["n"], "viridis", 0, vmax, "MAE [cm]"),
                (100 * a["signed"] / a["n"], "coolwarm", -bmax, bmax, "signed error [cm] (red: too high)"))):
            ax = axes[r, c]
            im = ax.imshow(img.T.numpy(), origin="lower", extent=ext, cmap=cmap, vmin=lo, vmax=hi, aspect="equal")
            ax.axvline(0.0, color="w" if c == 0 else "k", lw=0.8, ls="--")
            ax.set_title(f"{t}: {lab}", fontsize=8)
            ax.tick_params(labelsize=7)
            fig.colorbar(im, ax=ax, fraction=0.025)
    axes[-1, 0].set_xlabel("x [m] (base at 0, ahead to the right)", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="a depth student (a preset with T-RCr)")
    ap.add_argument("--recording", required=True, help="a recording of `sparsewalk pretrain --recording`")
    ap.add_argument("--out", required=True, help="PREFIX of PREFIX.png and PREFIX.json")
    ap.add_argument("--envs", type=float, default=0.25, help="share of each cell's envs replayed (0-1]")
    args = ap.parse_args()
    if not 0 < args.envs <= 1:
        raise SystemExit(f"--envs {args.envs}: allowed a share in (0, 1]")
    policy, cfg, _ = load_policy(args.checkpoint)
    if getattr(policy, "trcr", None) is None:
        raise SystemExit(f"{args.checkpoint} (preset {cfg.preset!r}) has no terrain reconstructor: allowed a depth "
                         "student")
    rec = _read_recording(args.recording)
    envs = torch.cat([ids[: max(1, math.ceil(args.envs * len(ids)))]
                      for ids in ((rec.cell == c).nonzero().squeeze(-1) for c in rec.cell.unique())])
    acc = layout(policy, rec, envs)
    s = summary(acc)
    prefix = Path(args.out)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    plot(acc, prefix.with_suffix(".png"), f"{Path(args.checkpoint).name} on {Path(args.recording).name}, "
                                          f"{len(envs)} envs x {rec.dones.shape[0]} steps")
    prefix.with_suffix(".json").write_text(json.dumps({"checkpoint": args.checkpoint, "recording": args.recording,
                                                       "envs": len(envs), "types": s}, indent=1))
    for t, row in s.items():
        bands = "  ".join(f"{b}: {v['all']:.1f} (feet {v['footholds']:.1f}, pits {v['pits']:.1f}; "
                          f"{100 * v['share_of_error']:.0f} %)" for b, v in row.items() if b != "mae_cm")
        print(f"{t:22s} MAE {row['mae_cm']:.2f} cm  {bands}")


if __name__ == "__main__":
    main()
