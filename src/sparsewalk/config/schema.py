"""Configuration schema.

Every config is a frozen, keyword-only dataclass. ``__post_init__`` only validates: a wrong value raises
:class:`ConfigError` naming the field and the allowed range. Variants are built with
``dataclasses.replace`` in :mod:`sparsewalk.config.presets`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal


class ConfigError(ValueError):
    """A config value is out of its allowed range."""


def _check(cond: bool, name: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ConfigError(f"invalid config value {name}={value!r}: allowed {allowed}")


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _check(isinstance(v, (int, float)) and v > 0 and math.isfinite(v), f"{type(obj).__name__}.{n}", v, "> 0")


def _non_negative(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _check(isinstance(v, (int, float)) and v >= 0 and math.isfinite(v), f"{type(obj).__name__}.{n}", v, ">= 0")


def _range(obj: Any, name: str, lo_min: float = -math.inf, hi_max: float = math.inf) -> None:
    lo, hi = getattr(obj, name)
    _check(
        lo_min <= lo <= hi <= hi_max,
        f"{type(obj).__name__}.{name}",
        (lo, hi),
        f"a pair (low, high) with {lo_min} <= low <= high <= {hi_max}",
    )


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Physics engine settings."""

    backend: Literal["mujoco", "warp"] = "mujoco"
    """Physics backend: 'mujoco' (C engine, CPU) or 'warp' (MuJoCo Warp, GPU; `pip install 'sparsewalk[gpu]'`)."""
    dt: float = 0.005
    """Physics time step [s]."""
    decimation: int = 4
    """Physics steps per control step (0.005 s x 4 = 50 Hz control)."""
    nthread: int = 0
    """Physics threads; 0 uses every core."""
    solver_iterations: int = 8
    """Constraint-solver iterations per physics step."""
    warp_device: Literal["auto", "cuda", "cpu"] = "auto"
    """warp backend: 'auto' takes the first GPU, 'cuda' requires one, 'cpu' uses Warp's CPU device (tests)."""
    warp_cpu_fallback: bool = True
    """warp backend with 'auto' and no GPU: fall back to Warp's CPU device (else refuse)."""
    warp_graph: bool = True
    """warp backend on CUDA: replay the physics steps of a control step from a captured graph."""
    warp_nconmax: int = 64
    """warp backend: contacts allocated per world."""
    warp_njmax: int = 256
    """warp backend: constraint rows allocated per world."""

    def __post_init__(self) -> None:
        _positive(self, "dt", "decimation", "solver_iterations", "warp_nconmax", "warp_njmax")
        _check(self.dt <= 0.05, "SimConfig.dt", self.dt, "0 < dt <= 0.05 s")
        _non_negative(self, "nthread")

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.dt * self.decimation


@dataclass(frozen=True, kw_only=True)
class CommandConfig:
    """Velocity commands (paper, Sec. II-C 'Command Sampling')."""

    lin_vel_x: tuple[float, float] = (0.0, 1.5)
    """Forward velocity command range [m/s], body frame."""
    min_forward: float = 0.3
    """Forward commands below this are clamped to 0 [m/s]."""
    ang_vel_yaw: tuple[float, float] = (-1.2, 1.2)
    """Yaw-rate range [rad/s], drawn only when the forward command is 0."""
    resample_s: float = 10.0
    """Commands are resampled on this timer [s]."""
    heading_gain: float = 0.0
    """When > 0, forward commands steer back toward +x (the tracks' direction): every control step the
    yaw-rate command becomes clip(heading_gain * wrap(0 - yaw), ang_vel_yaw), as legged_gym's heading
    command does. 0 keeps the paper's sampling (a yaw rate only when vx = 0) [1/s]."""

    def __post_init__(self) -> None:
        _range(self, "lin_vel_x", 0.0, 5.0)
        _range(self, "ang_vel_yaw", -5.0, 5.0)
        _non_negative(self, "min_forward", "heading_gain")
        _positive(self, "resample_s")


@dataclass(frozen=True, kw_only=True)
class ObsConfig:
    """Proprioceptive observation o_t (paper eq. 1): [omega, g, cmd, q, qd, a_prev], 45 values."""

    history: int = 10
    """Frames of o_t given to the actor (H1)."""
    scale_ang_vel: float = 0.25
    """Scale of the base angular velocity."""
    scale_lin_vel: float = 2.0
    """Scale of the base linear velocity (privileged state and forward command)."""
    scale_dof_pos: float = 1.0
    """Scale of joint positions (relative to the default pose)."""
    scale_dof_vel: float = 0.05
    """Scale of joint velocities."""
    scale_yaw_cmd: float = 0.25
    """Scale of the yaw-rate command."""
    noise: bool = True
    """Add uniform observation noise (legged_gym's noise model)."""
    noise_level: float = 1.0
    """Multiplier of every noise amplitude below."""
    noise_ang_vel: float = 0.2
    """Noise amplitude of the angular velocity [rad/s]."""
    noise_gravity: float = 0.05
    """Noise amplitude of the projected gravity."""
    noise_dof_pos: float = 0.01
    """Noise amplitude of joint positions [rad]."""
    noise_dof_vel: float = 1.5
    """Noise amplitude of joint velocities [rad/s]."""
    clip: float = 100.0
    """Observations are clipped to +-clip after scaling."""
    heightmap_floor: float = -1.5
    """Lowest value of H^b and H^f (terrain height minus base height, h(p) - z_base [m]); the highest is 1.0.
    -1.5 shows every pit at its depth. The campaign's -0.42 shows every pit of Appendix B (0.3-0.7 m deep) as one
    depth while the base is above 0.12 m, so the maps cannot tell a shallow pit from a deep one: a teacher
    trained on the exact depths fell on shallow pits only because it saw them (docs/terrain.md, session 28)."""
    heightmap_pit_value: float | None = None
    """What every map cell below ``heightmap_floor`` reads [m]: None, the floor itself (a clip). Below the floor, a
    single low value shows every pit at one depth that looks deep: with floor -0.42 and -1.0, a 0.3 m pit looks
    like a 0.7 m one (docs/terrain.md, session 29)."""

    heightmap_shift: float = 0.0
    """Not the paper's (0: off). With ``--env.policy-heightmaps`` (the teacher): the probability, per env and
    control step, that the actor's H^b and H^f are moved by one 5 cm cell, forward, back, left or right (one of
    the four at random; the border cells repeat). The critic's maps stay exact. A depth student's maps are off by
    about a cell at the edges, and a teacher whose actions move with such a shift is hard to imitate (docs/model.md,
    session 32: one cell moved the published teacher's actions by 0.14-0.25 MSE, session 19's by 0.07-0.15)."""

    def __post_init__(self) -> None:
        _check(0.0 <= self.heightmap_shift <= 1.0, "ObsConfig.heightmap_shift", self.heightmap_shift,
               "a probability in [0, 1] (0: off)")
        _positive(self, "history", "scale_ang_vel", "scale_lin_vel", "scale_dof_pos", "scale_dof_vel",
                  "scale_yaw_cmd", "clip")
        _check(-1.5 <= self.heightmap_floor < 0.0, "ObsConfig.heightmap_floor", self.heightmap_floor,
               "-1.5 <= heightmap_floor < 0 [m] (below the terrain height under a standing robot, about -0.28)")
        if self.heightmap_pit_value is not None:
            _check(-1.5 <= self.heightmap_pit_value < self.heightmap_floor, "ObsConfig.heightmap_pit_value",
                   self.heightmap_pit_value, f"None or -1.5 <= heightmap_pit_value < heightmap_floor "
                   f"({self.heightmap_floor}) [m]")
        _non_negative(self, "noise_level", "noise_ang_vel", "noise_gravity", "noise_dof_pos", "noise_dof_vel")


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Reward weights of the paper's Table 1 (feet-edge comes with the terrain issue).

    As in legged_gym, each weight is multiplied by the control period, so the weights are per second.
    """

    lin_vel_tracking: float = 1.5
    """exp(-||min(v,v_cmd) - v_cmd||^2 / sigma); the min is taken on the forward axis."""
    ang_vel_tracking: float = 0.5
    """exp(-(w_yaw - w_cmd)^2 / sigma)."""
    lin_vel_z: float = -2.0
    """v_z^2."""
    ang_vel_xy: float = -0.05
    """||w_xy||^2."""
    orientation: float = -1.0
    """g_x^2 + g_y^2."""
    torques: float = -1.0e-5
    """sum tau^2."""
    action_rate: float = -0.01
    """sum (a_t - a_{t-1})^2."""
    smoothness: float = -0.01
    """sum (a_t - 2 a_{t-1} + a_{t-2})^2."""
    joint_power: float = -2.0e-5
    """sum |tau| |qd|."""
    joint_acc: float = -2.5e-7
    """sum qdd^2."""
    joint_error: float = -0.01
    """sum (q - q_default)^2."""
    collision: float = -10.0
    """Number of thighs and shanks with contact force > 0.1 N."""
    stumble: float = -1.0
    """1 if any foot has |F_xy| > 4 |F_z|."""
    feet_edge: float = -1.0
    """sum_i c_i sum_d omega_d E_d[p_i] (paper eq. 3): feet in contact near terrain edges."""
    foothold: float = -50.0
    """Soft terrain only (``--env.soft-terrain-iterations``): touchdowns whose foot is over a pit of the sparse
    tile (BeamDojo's stage 1). Per touchdown, so with the control period -50 costs 1.0 a miss. Untuned."""
    torso_clearance: float = 0.0
    """Not the paper's (0: off): max(0, target - c) [m], c the base height above the highest terrain under the
    torso's footprint (H^b cells within 0.25 m along and 0.1 m across the body; needs the heightmaps). The campaign
    (since session 28): the teacher walked balance beams level 0 with its base at 0.17 m, 6 cm lower than on the
    platforms, and its torso scraped the next stone that stood a few cm higher (docs/terrain.md)."""
    torso_clearance_target: float = 0.2
    """Target of ``torso_clearance`` [m]; the torso's underside is 0.055 m below the base."""
    tracking_sigma: float = 0.25
    """Width of the tracking kernels [(m/s)^2, (rad/s)^2]."""
    only_positive: bool = True
    """Clip the total step reward at 0 (legged_gym's only_positive_rewards), so that dying early never pays."""

    def __post_init__(self) -> None:
        _positive(self, "tracking_sigma", "torso_clearance_target")

    def weights(self) -> dict[str, float]:
        """Name -> weight of every reward term."""
        skip = {"tracking_sigma", "only_positive", "torso_clearance_target"}
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in skip}


TERRAIN_TYPES = ("stepping_stones_low", "stepping_stones_high", "balance_beams", "stepping_beams", "gaps", "flat")
SWEEP_TYPES = tuple(t for t in TERRAIN_TYPES if t != "flat")
"""The sparse types a crossing sweep (`--terrain all`) and a T-RCr recording cover: stones at two randomness
settings, balance beams, stepping beams, gaps."""
"""Tile types: stepping stones with lower and higher randomness, balance beams, stepping beams, gaps, flat."""
NUM_LEVELS = 10


@dataclass(frozen=True, kw_only=True)
class TerrainConfig:
    """Sparse-foothold tiles (paper, Appendix B). Pairs (easy, hard) are interpolated linearly from
    level 0 to level 9. Lengths in metres."""

    resolution: float = 0.02
    """Cell size of the dense height grid [m]."""
    tile_width: float = 3.0
    """Tile width across the track [m]."""
    start_length: float = 1.5
    """Start platform length [m]."""
    goal_length: float = 1.5
    """Goal platform length [m]."""
    sparse_length: float = 6.0
    """Minimum length of the sparse part of the track [m] (whole cells are added up to at least this)."""
    pit_depth: tuple[float, float] = (0.3, 0.7)
    """Pit depth range [m], sampled per tile."""
    height_variation: tuple[float, float] = (0.05, 0.05)
    """Each stone, beam or gap platform top is offset by U(-h, h) [m]; h is interpolated over the levels like
    the other pairs (the paper: 0.05 at every level). A single number, as older configs store it, means
    (h, h)."""
    stone_size: tuple[float, float] = (0.5, 0.2)
    """Stepping-stone side [m]."""
    stone_gap_x: tuple[float, float] = (0.175, 0.25)
    """Gap between stones along x [m]."""
    stone_gap_y: tuple[float, float] = (0.1, 0.175)
    """Gap between stones along y [m]."""
    stone_jitter: tuple[float, float] = (0.0, 0.48)
    """Per-stone x/y offset amplitude, as a fraction of the x/y gap."""
    row_jitter: tuple[float, float] = (0.0, 0.48)
    """Offset amplitude of a whole row of stones along x, as a fraction of the x gap."""
    low_randomness_scale: float = 0.5
    """The lower-randomness stone set scales both jitters by this factor (the higher set uses 1.0)."""
    beam_width: tuple[float, float] = (0.4, 0.175)
    """Balance beams: stone width across the track [m]; the hardest level is a 0.175 m beam."""
    beam_row_offset: tuple[float, float] = (0.5, 0.0)
    """Balance beams: distance between the two staggered rows' centre lines [m]; 0 is a single row."""
    beam_level_power: float = 1.0
    """Balance beams: the difficulty of level L is (L / 9) ** p instead of L / 9 (the same tiles at levels 0 and
    9). p < 1 spaces the levels finer at the hard end and coarser at the easy end, and keeps Appendix B's level-0
    tiles in the ladder: with 0.5 the levels are Appendix B's 0, 3.0, 4.2, 5.2, 6.0, 6.7, 7.3, 7.9, 8.5 and 9 (a
    training-only ladder since session 25, docs/terrain.md). 1 is Appendix B's."""
    beam_continuous_share: float = 0.0
    """Balance beams, training only (0, Appendix B's, in every eval): the share of balance-beam tiles that are one
    continuous beam of width ``beam_continuous_width`` at the tile's difficulty, in place of the two rows. Appendix
    B's rows become one beam only at level 9, which a curriculum that stalls at level 6-7 never reaches, and the
    campaign teacher that crosses level 7 fell off a continuous flat beam 0.5 m wide (docs/terrain.md, session 34)."""
    beam_continuous_width: tuple[float, float] = (0.7, 0.175)
    """Balance beams: width of the continuous training beams of ``beam_continuous_share`` [m], from the easiest
    level (0.7 m: the campaign teacher crossed a flat one in 20 of 20 runs) to the hardest (Appendix B's level-9
    beam)."""
    beam_stone_length: float = 0.4
    """Balance beams: stone length along x [m]."""
    beam_stone_gap: tuple[float, float] = (0.1, 0.4)
    """Balance beams: gap between consecutive stones of one row [m]. The other row is offset by half a pitch;
    at the hardest level the gap equals the stone length, so that the two rows' stones close into one
    continuous line once the rows coincide. While the rows overlap across the track, stones are shortened to
    half a pitch so that the rows' stones abut instead of overlapping (docs/terrain.md)."""
    stepping_beam_length: tuple[float, float] = (0.5, 0.15)
    """Stepping beams: stone length along x [m]; the hardest level is 0.15 m beams."""
    stepping_beam_gap: tuple[float, float] = (0.175, 0.275)
    """Stepping beams: gap along x [m]."""
    stepping_beam_rows: int = 4
    """Stepping beams: rows of stones that merge into one beam."""
    stepping_beam_stone_width: float = 0.4
    """Stepping beams: stone width across the track [m]."""
    stepping_beam_spacing_y: tuple[float, float] = (0.175, 0.0)
    """Stepping beams: spacing between rows [m]; 0 merges them into one beam."""
    gap_width: tuple[float, float] = (0.1, 0.7)
    """Gaps: gap width [m]."""
    gap_platform_length: float = 1.0
    """Gaps: length of the platforms between gaps [m]."""

    def __post_init__(self) -> None:
        if isinstance(self.height_variation, (int, float)):  # configs written before it became a pair
            object.__setattr__(self, "height_variation", (float(self.height_variation),) * 2)
        _positive(self, "resolution", "tile_width", "start_length", "goal_length", "sparse_length",
                  "beam_level_power", "beam_stone_length", "stepping_beam_stone_width", "gap_platform_length",
                  "stepping_beam_rows")
        _check(self.resolution <= 0.025, "TerrainConfig.resolution", self.resolution, "0 < resolution <= 0.025 m")
        _check(self.sparse_length >= 6.0, "TerrainConfig.sparse_length", self.sparse_length, ">= 6.0 m")
        _non_negative(self, "low_randomness_scale")
        _check(len(self.height_variation) == 2 and min(self.height_variation) >= 0, "TerrainConfig.height_variation",
               self.height_variation, "a pair (easy, hard) of offsets >= 0 [m]")
        _range(self, "pit_depth", 0.05, 5.0)
        _check(isinstance(self.beam_continuous_share, (int, float)) and 0 <= self.beam_continuous_share <= 1,
               "TerrainConfig.beam_continuous_share", self.beam_continuous_share,
               "a share in [0, 1] (0: Appendix B's balance beams only)")
        for name in ("stone_size", "stone_gap_x", "stone_gap_y", "beam_width", "beam_stone_gap", "stepping_beam_length",
                     "stepping_beam_gap", "gap_width", "beam_continuous_width"):
            lo, hi = getattr(self, name)
            _check(lo > 0 and hi > 0, f"TerrainConfig.{name}", (lo, hi), "positive sizes")
        for name in ("stone_jitter", "row_jitter"):
            lo, hi = getattr(self, name)
            _check(0 <= lo < 0.5 and 0 <= hi < 0.5, f"TerrainConfig.{name}", (lo, hi),
                   "fractions in [0, 0.5): larger offsets would push a stone out of its cell into its neighbour")
        _check(self.low_randomness_scale <= 1.0, "TerrainConfig.low_randomness_scale", self.low_randomness_scale,
               "0 <= scale <= 1")
        for name in ("stone_size", "beam_width", "beam_continuous_width"):
            _check(max(getattr(self, name)) <= self.tile_width, f"TerrainConfig.{name}", getattr(self, name),
                   f"stones no wider than the tile ({self.tile_width} m)")
        lo, hi = self.beam_row_offset
        _check(min(lo, hi) >= 0 and max(lo, hi) + max(self.beam_width) <= self.tile_width,
               "TerrainConfig.beam_row_offset", (lo, hi), "offsets >= 0 that keep both rows on the tile")
        rows_w = self.stepping_beam_rows * self.stepping_beam_stone_width + (self.stepping_beam_rows - 1) * max(
            self.stepping_beam_spacing_y)
        _check(rows_w <= self.tile_width, "TerrainConfig.stepping_beam_stone_width", self.stepping_beam_stone_width,
               f"rows x width + spacing <= tile width {self.tile_width} m (got {rows_w:.3f} m)")
        _check(min(self.stepping_beam_spacing_y) >= 0, "TerrainConfig.stepping_beam_spacing_y",
               self.stepping_beam_spacing_y, "spacings >= 0")


ARRIVAL_LEVELS = ("own", "peers")


@dataclass(frozen=True, kw_only=True)
class CurriculumConfig:
    """Terrain curricula: the level curriculum (Rudin et al. 2022) and the terrain progressive curriculum
    (paper, Sec. II-C)."""

    level_curriculum: bool = True
    """Move an env up a level after it walks more than half the track, down after it covers less than half
    the commanded distance."""
    max_init_level: int = 4
    """Initial levels are drawn uniformly from 0..max_init_level."""
    progressive: bool = True
    """Sparse-class envs start on lower-randomness stones and move to the other sparse types with p_prog;
    when off, they draw uniformly from all four sparse types from the start."""
    p_max: float = 0.7
    """Final p_prog."""
    progress_start: int = 100
    """T_start [PPO iterations]."""
    progress_end: int = 1000
    """T_end [PPO iterations]."""
    class_weights: tuple[float, float, float] = (0.6, 0.2, 0.2)
    """Shares of envs on the sparse types, on gaps and on flat terrain (mixed terrain)."""
    variants: int = 4
    """Random tiles per (type, level)."""
    spawn_on_track: float = 0.0
    """Probability that an env starts on a random foothold of the sparse part (centred on a stone or beam at
    least 0.15 m wide) instead of the start platform; such episodes do not move the level curriculum."""
    spawn_y_jitter: float = 0.0
    """Half-width [m] of a uniform lateral offset of the start on the start platform (0: the tile's centre line,
    as the eval always starts). A training aid: a policy that always starts on the centre line can cross by a
    memorised motion instead of finding the footholds in its map (docs/terrain.md)."""
    adaptive_types: float = 0.0
    """Share of the progressive curriculum's draws among the advanced sparse types (higher-randomness stones,
    balance beams, stepping beams) weighted by how often each type fails: a type is drawn with probability
    (1 - a) / 3 + a x f / sum(f), f its failure rate (the share of its ended episodes that moved down a level,
    a moving average over about 200 env steps). 0 is the paper's uniform draw; a training aid that sends more
    envs to the type that lags (docs/terrain.md)."""
    revisit: float = 0.0
    """Probability that an episode is played at an easier level than the env has reached on its tile type,
    drawn uniformly from 0 to one below it; such episodes do not move the level curriculum. 0 (the paper) plays
    every episode at the env's level. A training aid against forgetting the easy levels that the curriculum
    has left behind (docs/terrain.md)."""
    revisit_focus: float = 0.0
    """Share of the revisits' level draws weighted by how often each easier (type, level) cell's recent revisits
    failed: level l below the env's level L is drawn with probability (1 - F) / L + F x f_l / sum(f), f the
    cells' failure rates (decayed counts, a memory of about 1,000 env steps). 0 draws uniformly. Our addition: a
    training aid that sends the revisits where the policy has forgotten or never learned a level, instead of
    spreading them over levels it crosses (docs/terrain.md)."""
    tile_focus: float = 0.0
    """Share of the tile draws weighted by how often each tile's recent episodes failed: within the (type, level)
    cell an episode plays, variant v is drawn with probability (1 - F) / V + F x f_v / sum(f), f the tiles' failure
    rates (an episode fails when it covers less than half the commanded distance; decayed counts with one failure
    in two episodes to start, a memory of about 10,000 env steps). 0 draws uniformly. Our addition: a training aid
    (hard-example mining, as prioritized level replay) for the rare tiles of a cell that the policy has not
    learned, such as a raised first stone of a balance-beam row that stubs the feet (docs/terrain.md)."""
    arrival_level: str = "own"
    """The level of an env that a reset sends to another tile type (mixed terrain). 'own': the level it had
    reached on that type when it last played it. 'peers': the level that one of the latest 64 episodes on that
    type, drawn at random, left its env at (after its promotion or demotion), so that an env joins the policy's
    frontier there. Our addition, a training aid: with the advanced types drawn
    a few times per env in a run, 'own' levels stay near their initial draws, and a type the policy crosses to
    level 7 was trained mostly at levels 2-5 (docs/terrain.md)."""
    soft_promote_miss: float = 0.1
    """Soft terrain: an env moves up a level only if at most this share of its touchdowns were over pits."""
    soft_demote_miss: float = 0.3
    """Soft terrain: an env moves down a level if more than this share of its touchdowns were over pits."""

    def __post_init__(self) -> None:
        _check(isinstance(self.spawn_y_jitter, (int, float)) and 0 <= self.spawn_y_jitter <= 1.0,
               "CurriculumConfig.spawn_y_jitter", self.spawn_y_jitter, "a half-width in [0, 1] m")
        _check(0 <= self.spawn_on_track <= 1, "CurriculumConfig.spawn_on_track", self.spawn_on_track,
               "a probability in [0, 1]")
        _check(0 <= self.soft_promote_miss <= self.soft_demote_miss <= 1,
               "CurriculumConfig.soft_promote_miss/soft_demote_miss", (self.soft_promote_miss, self.soft_demote_miss),
               "shares with 0 <= promote <= demote <= 1")
        _check(0 <= self.max_init_level < NUM_LEVELS, "CurriculumConfig.max_init_level", self.max_init_level,
               f"0-{NUM_LEVELS - 1}")
        _check(0 <= self.adaptive_types <= 1, "CurriculumConfig.adaptive_types", self.adaptive_types,
               "a share in [0, 1] (0: uniform over the advanced types)")
        _check(0 <= self.revisit_focus <= 1, "CurriculumConfig.revisit_focus", self.revisit_focus,
               "a share in [0, 1] (0: revisited levels drawn uniformly)")
        _check(0 <= self.tile_focus <= 1, "CurriculumConfig.tile_focus", self.tile_focus,
               "a share in [0, 1] (0: the tiles of a cell drawn uniformly)")
        _check(self.arrival_level in ARRIVAL_LEVELS, "CurriculumConfig.arrival_level", self.arrival_level,
               f"one of {ARRIVAL_LEVELS}")
        _check(0 <= self.revisit < 1, "CurriculumConfig.revisit", self.revisit,
               "a probability in [0, 1) (0: every episode at the env's level)")
        _check(0 <= self.p_max <= 1, "CurriculumConfig.p_max", self.p_max, "0 <= p_max <= 1")
        _check(0 <= self.progress_start < self.progress_end, "CurriculumConfig.progress_start/progress_end",
               (self.progress_start, self.progress_end), "0 <= T_start < T_end")
        _check(all(w >= 0 for w in self.class_weights) and sum(self.class_weights) > 0,
               "CurriculumConfig.class_weights", self.class_weights, "non-negative shares with a positive sum")
        _positive(self, "variants")


@dataclass(frozen=True, kw_only=True)
class TerminationConfig:
    """Episode ends. Timeouts are truncations (they bootstrap); the rest are terminations."""

    episode_s: float = 20.0
    """Episode length [s]; reaching it is a truncation."""
    max_roll: float = 0.8
    """Terminate when |roll| exceeds this [rad]."""
    max_pitch: float = 1.0
    """Terminate when |pitch| exceeds this [rad]."""
    torso_contact: bool = True
    """Terminate when the torso touches anything."""
    min_base_height: float = -0.1
    """Terminate when the base drops below this height [m] (platform tops are at 0: fell into a pit)."""
    goal_margin: float = 0.75
    """On a tile, the episode ends as a truncation (it bootstraps) once the base is this far past the sparse
    part [m], on the goal platform: without it, robots that cross would walk off the tile's end and fall."""
    foot_in_pit: float = 0.0
    """On a tile, terminate when a foot's centre is more than this below the nominal top z = 0 [m]: a foot in
    a pit. 0 turns it off (the paper's falls only). Training-only: with shallow pits (0.3 m) a leg can stand on
    the pit floor, so a misstep need not end the episode and a policy can learn to use the floor; the crossing
    eval keeps the paper's falls (docs/terrain.md)."""

    def __post_init__(self) -> None:
        _positive(self, "episode_s", "max_roll", "max_pitch")
        _non_negative(self, "goal_margin", "foot_in_pit")
        _check(self.max_roll <= math.pi and self.max_pitch <= math.pi, "TerminationConfig.max_roll/max_pitch",
               (self.max_roll, self.max_pitch), "0 < limit <= pi")


@dataclass(frozen=True, kw_only=True)
class RandomizationConfig:
    """Domain randomisation with the maker's ranges (reference README), resampled at every reset."""

    enabled: bool = True
    """Master switch for all randomisation below."""
    friction: tuple[float, float] = (0.5, 1.25)
    """Friction coefficient of every geom."""
    added_mass: tuple[float, float] = (-3.0, 3.0)
    """Mass added to the torso [kg]."""
    com_x: tuple[float, float] = (-0.05, 0.01)
    """Torso CoM offset along x [m]."""
    com_yz: tuple[float, float] = (-0.03, 0.03)
    """Torso CoM offset along y and z [m]."""
    motor_strength: tuple[float, float] = (0.8, 1.2)
    """Scale of the PD torque."""
    kp_factor: tuple[float, float] = (0.75, 1.25)
    """Scale of Kp."""
    kd_factor: tuple[float, float] = (0.5, 1.5)
    """Scale of Kd."""
    push_interval_s: float = 15.0
    """Random pushes every this many seconds; 0 disables them."""
    push_vel: float = 1.0
    """A push sets the base xy velocity to U(-push_vel, push_vel) [m/s]."""
    init_joint_scale: tuple[float, float] = (0.5, 1.5)
    """Initial joint positions are the default pose times U(low, high)."""
    action_delay_s: tuple[float, float] = (0.0, 0.0)
    """Actuator delay, drawn per episode from U(low, high) [s] and rounded to physics steps: for that long
    into each control step the motors still track the previous joint targets. Below one control period.
    (0, 0), the default, is no delay; the sim-to-sim check (``sparsewalk sim2sim``) applies 10 ms, and
    (0, 0.015) trains a policy for it (README, sim-to-sim)."""

    def __post_init__(self) -> None:
        _range(self, "friction", 0.0, 5.0)
        _range(self, "added_mass", -5.0, 20.0)
        _range(self, "com_x", -0.2, 0.2)
        _range(self, "com_yz", -0.2, 0.2)
        _range(self, "motor_strength", 0.0, 3.0)
        _range(self, "kp_factor", 0.0, 5.0)
        _range(self, "kd_factor", 0.0, 5.0)
        _range(self, "init_joint_scale", 0.0, 2.0)
        _range(self, "action_delay_s", 0.0, 1.0)
        _non_negative(self, "push_interval_s", "push_vel")


# Torso box of the Lite3 MJCF (half sizes, body frame): a camera mount must lie outside it.
_TORSO_HALF = (0.235, 0.092, 0.055)


@dataclass(frozen=True, kw_only=True)
class DepthConfig:
    """Egocentric depth camera: the head-mounted RealSense D435i of the paper's Lite3, ray cast at 10 Hz.

    Preprocessing (the deploy runner applies the same steps to real frames): metric z-depth [m], invalid
    pixels (0) set to ``far``, clipped to [near, far], then normalised to ``(d - near) / (far - near) - 0.5``
    in [-0.5, 0.5].
    """

    enabled: bool = False
    """Render depth frames and add the 'depth' group (N, frames, H, W) to the observations."""
    height: int = 58
    """Image height [px]."""
    width: int = 87
    """Image width [px]."""
    hfov_deg: float = 87.0
    """Horizontal field of view [deg] (D435i depth: 87)."""
    vfov_deg: float = 58.0
    """Vertical field of view [deg] (D435i depth: 58)."""
    mount_pos: tuple[float, float, float] = (0.27, 0.0, 0.02)
    """Camera position in the torso frame [m]: on the front face of the Lite3 head, 2 cm above the torso centre."""
    mount_pitch_deg: float = 28.65
    """Downward pitch of the optical axis from the torso's x axis [deg] (0.5 rad)."""
    near: float = 0.2
    """Closest depth kept [m]; nearer values are clipped to it."""
    far: float = 2.0
    """Farthest depth kept [m]; farther values and invalid pixels become it."""
    rate_hz: float = 10.0
    """Frame rate [Hz]; must divide the control rate (50 Hz: a frame every 5 control steps)."""
    frames: int = 2
    """Latest frames given to the policy (H2)."""
    latency_s: tuple[float, float] = (0.02, 0.06)
    """Range of the per-episode delay from capture to delivery [s], rounded to control steps, below one frame period."""
    noise: bool = True
    """Master switch of every noise below (and of the latency randomisation: without noise the delay is the low end)."""
    noise_std_base: float = 0.002
    """Gaussian depth noise: std = base + per_m2 * d^2 [m]."""
    noise_std_per_m2: float = 0.004
    """Distance-squared growth of the Gaussian noise std [1/m] (D435i: about 2 % at 2 m)."""
    dropout_prob: float = 0.01
    """Probability that a pixel is missing (invalid)."""
    holes_per_frame: float = 1.0
    """Mean number (Poisson) of missing elliptical holes per frame."""
    hole_radius_px: tuple[float, float] = (2.0, 6.0)
    """Range of the hole radii [px]."""
    edge_threshold: float = 0.05
    """A pixel lies on a depth discontinuity when a 4-neighbour differs by more than this [m]."""
    edge_noise_prob: float = 0.3
    """Probability that a discontinuity pixel is missing or takes its far neighbour's depth (flying pixels)."""
    noise_scale: tuple[float, float] = (1.0, 1.0)
    """Range of a per-episode factor on the sensor model's probabilities, noise std and hole rate: (0, 1.5)
    trains on everything from clean frames to heavier noise than the model's; (1, 1) keeps the model fixed."""
    pos_jitter: float = 0.01
    """Per-episode uniform jitter of the camera position, each axis [m]."""
    pitch_jitter_deg: float = 1.0
    """Per-episode uniform jitter of the camera pitch [deg]."""
    caster: Literal["auto", "numba", "warp"] = "auto"
    """Ray caster of the frames: 'numba' on the host's cores, 'warp' the same algorithm as a Warp kernel on the
    env's device (needs the ``gpu`` extra; on the CPU it runs on Warp's CPU device); 'auto' is 'warp' when the
    env runs on CUDA (``--train.device``), else 'numba'."""

    def __post_init__(self) -> None:
        _check(isinstance(self.height, int) and 8 <= self.height <= 480, "DepthConfig.height", self.height,
               "an integer 8-480 px")
        _check(isinstance(self.width, int) and 8 <= self.width <= 848, "DepthConfig.width", self.width,
               "an integer 8-848 px")
        for name in ("hfov_deg", "vfov_deg"):
            v = getattr(self, name)
            _check(10.0 <= v <= 150.0, f"DepthConfig.{name}", v, "10-150 degrees")
        _check(-90.0 <= self.mount_pitch_deg <= 90.0, "DepthConfig.mount_pitch_deg", self.mount_pitch_deg,
               "-90 to 90 degrees")
        inside = all(abs(c) < h for c, h in zip(self.mount_pos, _TORSO_HALF))
        _check(not inside, "DepthConfig.mount_pos", self.mount_pos,
               f"a point outside the torso box |x| < {_TORSO_HALF[0]}, |y| < {_TORSO_HALF[1]}, "
               f"|z| < {_TORSO_HALF[2]} m (body frame), e.g. the head (0.27, 0, 0.02)")
        _check(0.0 < self.near < self.far <= 20.0, "DepthConfig.near/far", (self.near, self.far),
               "0 < near < far <= 20 m")
        _positive(self, "rate_hz", "frames")
        _range(self, "latency_s", 0.0, 1.0)
        _range(self, "hole_radius_px", 0.0, 100.0)
        _range(self, "noise_scale", 0.0, 10.0)
        _non_negative(self, "noise_std_base", "noise_std_per_m2", "holes_per_frame", "edge_threshold",
                      "pos_jitter", "pitch_jitter_deg")
        for name in ("dropout_prob", "edge_noise_prob"):
            v = getattr(self, name)
            _check(0.0 <= v <= 1.0, f"DepthConfig.{name}", v, "a probability in [0, 1]")


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """The batched locomotion environment."""

    num_envs: int = 1024
    """Number of parallel environments."""
    terrain: str = "flat"
    """'flat' (a plane), 'mixed' (every tile type with the curricula), or one tile type (see TERRAIN_TYPES)."""
    level: int = -1
    """Fixed tile level 0-9 for every env (eval); -1 lets the curricula choose."""
    privileged_heightmaps: bool = False
    """Add H^b and H^f to the critic's privileged state s_t."""
    policy_heightmaps: bool = False
    """Give the actor the ground-truth H^b and H^f (the HMap GT upper bound)."""
    action_clip: float = 100.0
    """Actions are clipped to +-action_clip before scaling."""
    contact_threshold: float = 1.0
    """A foot is in contact when its normal force exceeds this [N]."""
    commands: CommandConfig = field(default_factory=CommandConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    terrain_cfg: TerrainConfig = field(default_factory=TerrainConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    soft_terrain_iterations: int = 0
    """Soft terrain (BeamDojo, Wang et al. 2025, stage 1) for the first N PPO iterations, then the real tiles
    (stage 2) in the same run; 0 is off. On soft terrain the physics is flat ground under the whole tile, while
    the observations, heightmaps, depth frames and edge masks come from the sparse tile; a touchdown over a pit
    costs ``rewards.foothold`` instead of a fall, and the level curriculum also asks for foothold accuracy
    (``curriculum.soft_promote_miss``, ``soft_demote_miss``). docs/terrain.md."""
    soft_terrain_types: tuple[str, ...] = ()
    """The tile types whose episodes run on soft terrain in stage 1; () every type. The others keep their real
    tiles throughout (e.g. ``balance_beams`` alone, for a teacher that crosses the other types already). No effect
    without ``soft_terrain_iterations`` (the evals set it to 0: the real tiles)."""

    def __post_init__(self) -> None:
        _check(all(t in TERRAIN_TYPES for t in self.soft_terrain_types), "EnvConfig.soft_terrain_types",
               self.soft_terrain_types, f"() (every type) or names among {list(TERRAIN_TYPES)}")
        _check(isinstance(self.num_envs, int) and self.num_envs > 0, "EnvConfig.num_envs", self.num_envs,
               "an integer >= 1")
        allowed = ("flat", "mixed", "stepping_stones") + TERRAIN_TYPES
        _check(self.terrain in allowed, "EnvConfig.terrain", self.terrain, f"one of {list(allowed)}")
        _check(self.level == -1 or 0 <= self.level < NUM_LEVELS, "EnvConfig.level", self.level,
               f"-1 (curriculum) or 0-{NUM_LEVELS - 1}")
        _check(not (self.level >= 0 and self.terrain == "mixed"), "EnvConfig.level", self.level,
               "-1 with terrain 'mixed' (a fixed level needs a single tile type)")
        _positive(self, "action_clip", "contact_threshold")
        _check(isinstance(self.soft_terrain_iterations, int) and self.soft_terrain_iterations >= 0,
               "EnvConfig.soft_terrain_iterations", self.soft_terrain_iterations, "an integer >= 0 (0: off)")
        _check(not (self.soft_terrain_iterations and self.terrain in ("flat",)), "EnvConfig.soft_terrain_iterations",
               self.soft_terrain_iterations, "0 with --env.terrain flat (soft terrain needs sparse tiles to see)")


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """PPO hyperparameters (legged_gym/rsl_rl defaults)."""

    actor_hidden: tuple[int, ...] = (512, 256, 128)
    """Actor MLP hidden sizes (ELU)."""
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    """Critic MLP hidden sizes (ELU)."""
    init_noise_std: float = 1.0
    """Initial action standard deviation."""
    num_steps: int = 24
    """Rollout steps per env per iteration."""
    epochs: int = 5
    """Passes over each rollout."""
    minibatches: int = 4
    """Minibatches per epoch."""
    sample_share: float = 1.0
    """Share of each rollout an epoch uses, split into ``minibatches``: a fresh random subset of its samples (the
    paper model: of its envs, each replayed over all T steps) per epoch. 1 (the default, rsl_rl's and the paper's)
    uses them all; 0.5 halves the update's work, at half the samples per Adam step (docs/model.md)."""
    clip: float = 0.2
    """PPO ratio clip."""
    value_clip: bool = True
    """Clip the value update like the ratio."""
    value_coef: float = 1.0
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    learning_rate: float = 1.0e-3
    """Initial Adam learning rate."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """'adaptive' scales the learning rate to keep the KL near desired_kl."""
    desired_kl: float = 0.01
    """Target KL for the adaptive schedule."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    normalize_obs: bool = True
    """Running mean/std normalisation of actor and critic inputs."""
    map_encoder: tuple[int, ...] = ()
    """MLP policies with heightmap inputs (hmap_gt): hidden sizes of an ELU MLP that encodes the heightmaps
    (H^b and H^f) of the actor and of the critic, each its own, before their MLPs; the last size is the
    encoding. () (the default, legged_gym's and the paper's) feeds the maps in directly. (128, 64) cuts the
    teacher's update to about 0.85x, the whole iteration to about 0.9x (docs/model.md)."""

    def __post_init__(self) -> None:
        _check(isinstance(self.map_encoder, (tuple, list)) and all(isinstance(h, int) and h > 0
                                                                   for h in self.map_encoder),
               "PPOConfig.map_encoder", self.map_encoder, "positive integers, or () for no encoder")
        _positive(self, "init_noise_std", "num_steps", "epochs", "minibatches", "clip", "learning_rate",
                  "desired_kl", "max_grad_norm")
        _non_negative(self, "value_coef", "entropy_coef")
        _check(isinstance(self.sample_share, (int, float)) and 0 < self.sample_share <= 1, "PPOConfig.sample_share",
               self.sample_share, "a share in (0, 1]")
        _check(0 < self.gamma <= 1, "PPOConfig.gamma", self.gamma, "0 < gamma <= 1")
        _check(0 <= self.lam <= 1, "PPOConfig.lam", self.lam, "0 <= lam <= 1")
        _check(all(isinstance(h, int) and h > 0 for h in self.actor_hidden + self.critic_hidden),
               "PPOConfig.actor_hidden/critic_hidden", (self.actor_hidden, self.critic_hidden),
               "positive integers")


@dataclass(frozen=True, kw_only=True)
class ModelConfig:
    """The policy architecture: 'mlp' (actor MLP over the proprioceptive history [+ heightmaps]) or 'paper'
    (terrain reconstructor + implicit-explicit estimator + actor, paper Table 5). The switches below only
    matter for 'paper'; each ablation preset flips exactly one of them."""

    kind: Literal["mlp", "paper"] = "mlp"
    """'mlp' or 'paper'."""
    map_source: Literal["reconstruction", "ground_truth", "depth_gru"] = "reconstruction"
    """What the estimator's map encoder sees: T-RCr's refined map, the ground-truth H^b (HMap GT), or no map
    at all with a 2D-GRU depth encoding in its place (w/o T-RCr)."""
    trcr_proprio: bool = True
    """T-RCr receives z^prop (False: w/o Prop)."""
    trcr_memory: Literal["gru", "mlp"] = "gru"
    """T-RCr's memory: a GRU, or an MLP with no recurrence (w/o GRU)."""
    refine: bool = True
    """U-Net refinement of the rough map (False: w/o Refine, the rough map goes to the policy)."""
    foot_target: Literal["heightmap", "clearance"] = "heightmap"
    """What z^f decodes to: the 4 x 5 x 5 foot heightmaps H^f, or the 4 foot clearances (w/o H^f)."""
    adasmpl: bool = True
    """Adaptive sampling of the ground-truth map as the policy's input (False: w/o AdaSmpl)."""
    adasmpl_window: int = 200
    """Episodes of the rolling window whose returns give CV(R) for p_smpl = tanh(CV(R))."""
    adasmpl_max_p: float = 1.0
    """Upper bound on p_smpl: p_smpl = min(tanh(CV(R)), adasmpl_max_p). 1 (the default) is the paper's rule; a
    lower cap is our deviation for distillation, where the curriculum keeps CV(R) high and the student would
    otherwise act on its own reconstruction in only a small share of episodes (docs/model.md)."""
    latent_dim: int = 16
    """Size of the VAE latent z and of the encodings z^b and z^f (the paper's 16)."""
    unet_channels: int = 4
    """Base channels of the U-Net refine decoder (its width is the main CPU cost)."""
    depth_cnn: Literal["paper", "mid", "fine"] = "paper"
    """T-RCr's depth CNN (``sparsewalk.models.paper.DEPTH_CNNS``): 'paper' is Table 5's (a stride-4 convolution and
    a stride-4 max-pool first); 'mid' has a stride-2 convolution in place of the max-pool; 'fine' four stride-2
    convolutions. Ours, to test whether the paper's early downsampling blurs the map: a memoryless probe says it
    does, the whole T-RCr trained offline has not shown it yet (docs/model.md, "Session 37", "Session 38")."""
    map_positions: bool = True
    """A learnable position embedding added to each of the 45 map tokens before the self-attention, so that a
    token says which local zone it encodes (as in the cross-modal transformer the paper cites, Yang et al. 2021).
    Zero at the start, so that a checkpoint written without it loads and acts unchanged. False: tokens without
    positions, as before session 21, when attention and mean pooling saw a bag of patches (docs/model.md)."""
    kl_weight: float = 0.001
    """Weight of the KL term of the VAE latent."""
    joint_minibatches: int = 0
    """How many minibatches of each PPO update replay the whole model and take the joint step on every loss
    (the first ones of the first epoch); 0 means all of them, as the paper trains. The other minibatches take a
    PPO step on the actor, the critic and the action std alone, over the actor inputs [o_t, z, v, z^f, z^b]
    recorded in the rollout: about 10x cheaper on CPU, at the price of fewer encoder and reconstruction steps."""
    trcr_epochs: int = 0
    """Extra epochs per update that train the terrain reconstructor alone: each minibatch replays only T-RCr
    over the rollout (z^prop computed without gradient) and takes a step on the rough MSE + refined L1. 0 (the
    paper) adds none. T-RCr replays cost about a third of a whole-model replay on CPU (docs/model.md)."""
    trcr_lr: float = 0.0
    """A fixed Adam learning rate for T-RCr's parameters (their own parameter group), while the rest of the model
    follows PPO's rate (``ppo.learning_rate``, adapted to ``ppo.desired_kl``). 0 (the default, the paper's one
    optimiser) gives T-RCr PPO's rate too. Our addition, for an RL fine-tune whose small action std holds the adaptive
    rate at its 1e-5 floor; at 1e-4 on the kickstarted student (session 35) the map got worse, not better
    (docs/model.md, "Session 35"). May change on ``--resume`` (the optimiser's state is mapped onto the new groups by
    parameter name)."""

    recon_edge_weight: float = 0.0
    """Extra weight of T-RCr's losses on the edge cells of H^b (a cell whose 3 x 3 neighbourhood spans more than
    0.1 m, both sides of every drop): they count 1 + w times, each loss a weighted mean. 0 (the paper) weighs every
    cell alike. Our addition, a training aid for the thin pits (the 10 cm slits of balance beams and gaps at level
    0) that an unweighted map fills in: they are a few cells of 561 (docs/model.md)."""

    def __post_init__(self) -> None:
        _positive(self, "adasmpl_window", "latent_dim", "unet_channels")
        _non_negative(self, "kl_weight", "joint_minibatches", "trcr_epochs", "recon_edge_weight", "trcr_lr")
        _check(isinstance(self.adasmpl_max_p, (int, float)) and 0.0 <= self.adasmpl_max_p <= 1.0,
               "ModelConfig.adasmpl_max_p", self.adasmpl_max_p, "a probability in [0, 1] (1: the paper's p_smpl)")
        for name, allowed in (("joint_minibatches", "an integer >= 0 (0: every minibatch)"),
                              ("trcr_epochs", "an integer >= 0 (0: no reconstruction-only epochs)")):
            _check(isinstance(getattr(self, name), int), f"ModelConfig.{name}", getattr(self, name), allowed)


RESUME_CHANGEABLE = ("env.curriculum", "env.commands", "env.rewards", "env.termination", "env.obs.heightmap_floor",
                     "env.obs.heightmap_pit_value", "ppo.epochs", "ppo.minibatches", "ppo.sample_share",
                     "ppo.entropy_coef", "ppo.value_coef", "ppo.clip", "ppo.desired_kl", "ppo.max_grad_norm",
                     "train.teacher", "train.teacher_mix", "train.teacher_mix_iterations", "train.teacher_coef",
                     "model.trcr_lr", "env.terrain_cfg.beam_continuous_share", "env.terrain_cfg.beam_continuous_width")
"""What ``--train.resume-changes`` may name: settings read afresh at every step or update. ``train.teacher`` (the
labeller, loaded when the run starts; no saved state depends on it) may be swapped for another of the same view
rules, e.g. a better teacher for a kickstarted student. ``model.trcr_lr`` regroups the optimiser: its saved state
is mapped onto the new parameter groups by name. A new
``env.curriculum.variants``, or new training-only continuous beams (``env.terrain_cfg.beam_continuous_*``), builds
the terrain pool anew: every env's episode restarts on one of its tiles, and the curriculum (each env's level on
each type, the failure counts) carries over (``LocomotionEnv.load_state_dict``)."""


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def resume_changeable(name: str) -> bool:
    """Whether ``--train.resume-changes`` may name ``name`` (a dotted config field or a section of them)."""
    return any(_under(name, p) for p in RESUME_CHANGEABLE)


def resume_accepts(field: str, names: tuple[str, ...]) -> bool:
    """Whether a change of the leaf ``field`` on ``--resume`` is allowed by ``--train.resume-changes names``
    (a named section covers its fields)."""
    return resume_changeable(field) and any(_under(field, n) for n in names)


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """The training run."""

    max_iterations: int = 3000
    """Total PPO iterations of the run (a resumed run continues up to this). Every preset sets its own:
    flat_blind 500 and hmap_gt 400 (their published runs), proposed and its ablations 3000 (no single
    published run)."""
    seed: int = 0
    """Seed of every random generator."""
    run_dir: str = "runs/flat_blind"
    """Directory for checkpoints, the resolved config and TensorBoard logs."""
    save_interval: int = 25
    """Write a checkpoint every this many iterations."""
    keep_policies: int = 0
    """Also keep a copy of the slim policy every this many iterations, as ``policies/policy_<iteration>.pt``
    in the run dir (for ``sparsewalk average`` or a later look); 0 keeps none. A multiple of save_interval."""
    torch_threads: int = 0
    """torch intra-op threads; 0 uses every core."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the env's torch logic, heightmaps, depth frames, networks and rollouts live: 'auto' is the
    physics backend's device (CUDA for ``--sim.backend warp`` on a GPU, else the CPU); 'cpu' keeps them on the
    host (Warp on a GPU then copies the state to the host after every step); 'cuda' requires Warp on CUDA."""
    init_from: str = ""
    """Warm start a new run from this checkpoint's policy: equal-shaped tensors are copied, and inputs this
    run adds after the checkpoint's (heightmaps after the proprioception) start from zero weights. From a
    checkpoint with the adaptive schedule, the run also starts at that run's learning rate (checkpoint.pt and
    policy.pt both record it) when it is lower than ppo.learning_rate: a trained policy's KL-adapted rate is
    often 10-50x lower, and the first full-rate Adam steps would undo what it learned. A policy.pt that does
    not record its rate (written before it did) starts at 1e-5, the bottom of the adaptive range."""
    init_curriculum: bool = False
    """With ``init_from``: also start the terrain curriculum where that run left it (the slim policy.pt records
    it): every env's level on each tile type, the failure counts and the rings of recent levels. It needs the
    same number of envs; the tiles' failure counts start afresh on a pool of another size. For a campaign whose
    run dir is gone, warm-started from its committed policy, so that it does not climb the levels again."""

    resume_changes: tuple[str, ...] = ()
    """On ``--resume``, config fields under these dotted names (e.g. ``env.curriculum.revisit`` or
    ``env.curriculum``) may differ from the checkpoint's: the run goes on from the saved state with the new
    values, and each change is printed and appended to ``config_changes.jsonl`` in the run dir. Only the
    settings that no saved state or tensor shape depends on may change: ``RESUME_CHANGEABLE``."""

    teacher: str = ""
    """Distil the paper's model from this checkpoint (a warm start; ``--model.kind paper`` only): an MLP policy
    that sees the ground-truth maps (preset ``hmap_gt``). Its critic, action std and o_t normaliser are
    copied, and every minibatch takes one step on MSE(action mean, the teacher's action mean) + the value loss
    + every reconstruction and estimator loss, in place of the PPO surrogate and entropy (DAgger: the envs act
    with the teacher's action with probability ``teacher_mix``, else with the student's mean)."""
    teacher_mix: tuple[float, float] = (1.0, 0.0)
    """(first, last) probability that an env acts with the teacher's action in a step of distillation,
    interpolated linearly over the first ``teacher_mix_iterations`` iterations, then held at last."""
    teacher_mix_iterations: int = 40
    """Iterations over which ``teacher_mix`` goes from its first value to its last."""
    teacher_coef: float = 0.0
    """With ``teacher``: 0 (the default) distils as above. > 0 keeps PPO (its surrogate and entropy, on the
    student's own sampled actions, the teacher never acting: ``teacher_mix`` must be 0 0) and adds
    ``teacher_coef`` x MSE(action mean, the teacher's action mean) to every minibatch's loss: kickstarting
    (Schmitt et al. 2018, "Kickstarting Deep Reinforcement Learning"), to fine-tune a distilled student with RL
    while the teacher's actions hold it near what it learned."""

    def __post_init__(self) -> None:
        for name in self.resume_changes:
            _check(resume_changeable(name), "TrainConfig.resume_changes", name,
                   f"fields under {', '.join(RESUME_CHANGEABLE)}")
        _positive(self, "max_iterations", "save_interval", "teacher_mix_iterations")
        _non_negative(self, "torch_threads", "keep_policies")
        _check(self.keep_policies % self.save_interval == 0, "TrainConfig.keep_policies", self.keep_policies,
               f"0 or a multiple of save_interval ({self.save_interval}): copies are made when a checkpoint is written")
        mix = self.teacher_mix
        _check(len(mix) == 2 and all(0.0 <= float(m) <= 1.0 for m in mix), "TrainConfig.teacher_mix", mix,
               "two probabilities in [0, 1]: (first, last)")
        _check(isinstance(self.teacher_coef, (int, float)) and self.teacher_coef >= 0, "TrainConfig.teacher_coef",
               self.teacher_coef, "a weight >= 0 (0: distil; > 0: PPO plus that weight x the action MSE to the teacher)")
        _check(not self.teacher_coef or self.teacher, "TrainConfig.teacher_coef", self.teacher_coef,
               "0 without --train.teacher (the weight of the action MSE to the teacher)")
        _check(not self.teacher_coef or tuple(float(m) for m in mix) == (0.0, 0.0), "TrainConfig.teacher_mix", mix,
               "0 0 with --train.teacher-coef > 0: PPO learns from the student's own sampled actions, so the "
               "teacher only labels (pass --train.teacher-mix 0 0)")

    def teacher_probability(self, iteration: int) -> float:
        """The probability that an env acts with the teacher's action at ``iteration``."""
        a, b = self.teacher_mix
        f = min(1.0, iteration / self.teacher_mix_iterations)
        return a + (b - a) * f


@dataclass(frozen=True, kw_only=True)
class Config:
    """Everything a run needs; saved next to every checkpoint."""

    preset: str = "flat_blind"
    """Name of the preset this config came from."""
    sim: SimConfig = field(default_factory=SimConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        steps = self.env.num_envs * self.ppo.num_steps
        _check(steps >= self.ppo.minibatches, "PPOConfig.minibatches", self.ppo.minibatches,
               f"<= num_envs * num_steps = {steps}")
        dc, control_hz = self.env.depth, 1.0 / self.sim.control_dt
        period = control_hz / dc.rate_hz
        _check(abs(period - round(period)) < 1e-6 and round(period) >= 1, "DepthConfig.rate_hz", dc.rate_hz,
               f"a divisor of the {control_hz:g} Hz control rate (e.g. 10 Hz: a frame every 5 control steps)")
        _check(dc.latency_s[1] < 1.0 / dc.rate_hz, "DepthConfig.latency_s", dc.latency_s,
               f"a range below one frame period ({1.0 / dc.rate_hz:g} s)")
        delay = self.env.randomization.action_delay_s
        _check(delay[1] < self.sim.control_dt, "RandomizationConfig.action_delay_s", delay,
               f"a range below one control period ({self.sim.control_dt:g} s)")
        _check(self.env.soft_terrain_iterations < self.train.max_iterations, "EnvConfig.soft_terrain_iterations",
               self.env.soft_terrain_iterations,
               f"fewer than --train.max-iterations ({self.train.max_iterations}): the switch to the real tiles must "
               "come before the run ends")
        _check(not (dc.enabled and self.env.terrain == "flat"), "EnvConfig.depth.enabled", dc.enabled,
               "True only with a terrain ('mixed' or a tile type): the depth camera ray casts the tiles")
        _check(not self.train.teacher or self.model.kind == "paper", "TrainConfig.teacher", self.train.teacher,
               "empty unless --model.kind paper (distillation trains the paper's model from an MLP teacher)")
        _check(not self.model.trcr_epochs or (self.model.kind == "paper" and self.model.map_source == "reconstruction"),
               "ModelConfig.trcr_epochs", self.model.trcr_epochs,
               "0 unless --model.kind paper with --model.map-source reconstruction (it trains the T-RCr)")
        _check(not self.model.trcr_lr or (self.model.kind == "paper" and self.model.map_source == "reconstruction"),
               "ModelConfig.trcr_lr", self.model.trcr_lr,
               "0 unless --model.kind paper with --model.map-source reconstruction (it is T-RCr's learning rate)")
        if self.model.kind == "paper":
            e, m = self.env, self.model
            _check(e.privileged_heightmaps, "EnvConfig.privileged_heightmaps", e.privileged_heightmaps,
                   "True with --model.kind paper (H^b and H^f are its supervision targets)")
            _check(not e.policy_heightmaps, "EnvConfig.policy_heightmaps", e.policy_heightmaps,
                   "False with --model.kind paper (the map reaches the policy through the estimator)")
            needs_depth = m.map_source != "ground_truth"
            _check(dc.enabled == needs_depth, "EnvConfig.depth.enabled", dc.enabled,
                   f"{needs_depth} with --model.map-source {m.map_source}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "Config":
        return _from_dict(Config, d)


def _from_dict(cls: type, d: dict[str, Any]) -> Any:
    kwargs = {}
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(d) - set(names)
    if unknown:
        raise ConfigError(f"unknown config fields for {cls.__name__}: {sorted(unknown)}; allowed {sorted(names)}")
    for k, v in d.items():
        f = names[k]
        sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if sub is not None and dataclasses.is_dataclass(sub):
            kwargs[k] = _from_dict(sub, v)
        elif isinstance(v, list):
            kwargs[k] = tuple(v)
        else:
            kwargs[k] = v
    return cls(**kwargs)
