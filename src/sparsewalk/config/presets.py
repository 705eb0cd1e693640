"""Named presets: factory functions that return a full :class:`Config`."""

from __future__ import annotations

import dataclasses
from typing import Callable

from sparsewalk.config.schema import Config, ConfigError, DepthConfig, ModelConfig, TrainConfig

# Default run lengths [PPO iterations], from the published runs (checkpoints/README.md):
FLAT_BLIND_ITERATIONS = 500
"""The published flat_blind policy stopped at iteration 475 (11.7 M env steps, 80 min on the 2-core host)."""
HMAP_GT_ITERATIONS = 400
"""The published hmap_gt run stopped at iteration 400 (9.8 M env steps, 81 min), warm-started from
flat_blind's policy with a stepping-stone ladder (its command is in checkpoints/README.md)."""
PROPOSED_ITERATIONS = 3000
"""No single published run: the proposed policy is five warm-started distillation runs from hmap_gt's policy
at 512 envs (609 iterations in all), so proposed and its ablations keep the long default."""


def flat_blind() -> Config:
    """Blind Lite3 on flat ground: proprioceptive history only (the foundation milestone)."""
    return Config(preset="flat_blind", train=TrainConfig(run_dir="runs/flat_blind",
                                                         max_iterations=FLAT_BLIND_ITERATIONS))


def hmap_gt() -> Config:
    """HMap GT (the paper's upper bound): blind proprioception plus the ground-truth body and feet
    heightmaps, no depth, on every terrain type with the level and progressive curricula."""
    base = flat_blind()
    return dataclasses.replace(
        base, preset="hmap_gt",
        env=dataclasses.replace(base.env, terrain="mixed", privileged_heightmaps=True, policy_heightmaps=True),
        train=dataclasses.replace(base.train, run_dir="runs/hmap_gt", max_iterations=HMAP_GT_ITERATIONS),
    )


CAMPAIGN_ITERATIONS = 4000
"""The campaign teacher runs for days across sessions (about 98 M env steps at 1,024 envs); it is resumed and
checkpointed, so the default only bounds a run."""


def campaign_teacher_settings(base: Config, adaptive_types: float = 0.0) -> Config:
    """The campaign's training settings on top of ``base`` (an ``hmap_gt`` config), as checkpoints/README.md
    describes them: forward commands 0.4-1.0 m/s steered back to the track, a quarter of the episodes started
    on the track, the progressive curriculum ramped over the first 300 iterations, 3 PPO epochs, and a foot
    more than 0.15 m below the tops ends a training episode. The preset keeps ``base``'s name."""
    e = base.env
    return dataclasses.replace(
        base,
        env=dataclasses.replace(
            e, commands=dataclasses.replace(e.commands, lin_vel_x=(0.4, 1.0), heading_gain=1.0),
            curriculum=dataclasses.replace(e.curriculum, spawn_on_track=0.25, progress_start=0, progress_end=300,
                                           adaptive_types=adaptive_types),
            termination=dataclasses.replace(e.termination, foot_in_pit=0.15)),
        ppo=dataclasses.replace(base.ppo, epochs=3))


CAMPAIGN_ADAPTIVE_TYPES = 0.75
"""``adaptive_types`` of the recipe comparison's ``adaptive`` recipe, the winner, and so of the campaign preset
(docs/recipes/index.md)."""


def hmap_gt_campaign() -> Config:
    """The campaign's teacher recipe (issue 23's winner, docs/recipes/index.md): ``hmap_gt`` with the campaign's
    commands, on-track starts, 3 PPO epochs, foot-in-pit ends and adaptive draws of the advanced sparse
    types. A training recipe of ours, not the paper's: ``hmap_gt`` keeps the paper's settings."""
    base = campaign_teacher_settings(hmap_gt(), CAMPAIGN_ADAPTIVE_TYPES)
    return dataclasses.replace(base, preset="hmap_gt_campaign",
                               train=dataclasses.replace(base.train, run_dir="runs/hmap_gt_campaign",
                                                         max_iterations=CAMPAIGN_ITERATIONS))


def proposed() -> Config:
    """The paper's method: depth + proprioception, T-RCr (rough MLP + U-Net refine) feeding the I-E
    estimator, asymmetric actor-critic, AdaSmpl, feet-edge reward, terrain progressive curriculum."""
    base = flat_blind()
    return dataclasses.replace(
        base, preset="proposed", model=ModelConfig(kind="paper"),
        env=dataclasses.replace(base.env, terrain="mixed", privileged_heightmaps=True,
                                depth=DepthConfig(enabled=True)),
        train=dataclasses.replace(base.train, run_dir="runs/proposed", max_iterations=PROPOSED_ITERATIONS),
    )


def proposed_campaign() -> Config:
    """The campaign's depth student (issue 24): ``proposed`` with the campaign teacher's training settings
    (commands, on-track starts, foot-in-pit ends, the progressive curriculum ramped over 300 iterations and
    adaptive draws of the advanced types). Distil it from the campaign teacher with ``--train.teacher`` and
    ``--ppo.epochs 1`` (scripts/campaign_student.sh); the paper's model and losses are unchanged."""
    base = campaign_teacher_settings(proposed(), CAMPAIGN_ADAPTIVE_TYPES)
    return dataclasses.replace(base, preset="proposed_campaign",
                               train=dataclasses.replace(base.train, run_dir="runs/proposed_campaign",
                                                         max_iterations=CAMPAIGN_ITERATIONS))


def _ablation(name: str, doc: str, model: dict | None = None, env: Callable[[Config], dict] | None = None):
    """A preset that differs from ``proposed`` only in the given model fields / env fields."""

    def make() -> Config:
        base = proposed()
        m = dataclasses.replace(base.model, **(model or {}))
        e = dataclasses.replace(base.env, **(env(base) if env else {}))
        return dataclasses.replace(base, preset=name, model=m, env=e,
                                   train=dataclasses.replace(base.train, run_dir=f"runs/{name}",
                                                             max_iterations=PROPOSED_ITERATIONS))

    make.__doc__ = doc
    make.__name__ = name
    return make


ABLATIONS: dict[str, Callable[[], Config]] = {
    "no_adasmpl": _ablation("no_adasmpl", "w/o AdaSmpl: the policy always sees the reconstruction.",
                            model={"adasmpl": False}),
    "no_ftedge": _ablation("no_ftedge", "w/o feet-edge reward.",
                           env=lambda b: {"rewards": dataclasses.replace(b.env.rewards, feet_edge=0.0)}),
    "no_terprog": _ablation("no_terprog", "w/o the terrain progressive curriculum: sparse types uniformly.",
                            env=lambda b: {"curriculum": dataclasses.replace(b.env.curriculum, progressive=False)}),
    "no_trcr": _ablation("no_trcr", "w/o T-RCr: depth through a CNN and a 2D-GRU, no reconstruction.",
                         model={"map_source": "depth_gru"}),
    "no_prop": _ablation("no_prop", "w/o Prop: T-RCr gets no proprioception.", model={"trcr_proprio": False}),
    "no_gru": _ablation("no_gru", "w/o GRU: an MLP instead of T-RCr's GRU.", model={"trcr_memory": "mlp"}),
    "no_refine": _ablation("no_refine", "w/o Refine: the rough map goes straight to the policy.",
                           model={"refine": False}),
    "no_hf": _ablation("no_hf", "w/o H^f: the estimator predicts foot clearances instead (Appendix C).",
                       model={"foot_target": "clearance"}),
}


PRESETS: dict[str, Callable[[], Config]] = {
    "flat_blind": flat_blind,
    "hmap_gt": hmap_gt,
    "hmap_gt_campaign": hmap_gt_campaign,
    "proposed": proposed,
    "proposed_campaign": proposed_campaign,
    **ABLATIONS,
}


def get_preset(name: str) -> Config:
    """Return the named preset, or raise :class:`ConfigError` listing the allowed names."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}: allowed {sorted(PRESETS)}") from None
