"""The ``sparsewalk`` command: train, eval, play and bench.

Configs are parsed only here. ``--preset`` picks the defaults; every config field can then be overridden
with its dotted name (for example ``--env.num-envs 512`` or ``--train.max-iterations 100``).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from sparsewalk.experiments import SUITE as SUITE_NAMES
from sparsewalk.config import PRESETS, Config, ConfigError, get_preset

USAGE = """usage: sparsewalk {train,eval,play,bench,terrain,info,export,average,deploy,sim2sim,experiment,report,pretrain} [OPTIONS]

Teach a Lite3 quadruped to walk over sparse footholds with PPO in MuJoCo.

commands:
  train   train a policy (PPO, asymmetric actor-critic); resumable
  eval    score a checkpoint: flat tracking, or with --terrain the crossing metrics (success, traversal, MEV, MAE)
  play    roll a checkpoint out and write a video (MP4 or GIF), rendered offscreen
  bench   throughput benchmarks: env, heightmap, depth, policy, train, deploy (`bench NAME --help`)
  terrain write a picture of one tile (top view, edge masks, body heightmap); last line: sparsity=...
  info    a preset's architecture: parameters of every module
  export  write the deployable ONNX graph of a checkpoint, with its metadata
  average average the policy weights of several checkpoints of one run into one slim checkpoint
  deploy  run an exported policy at 50 Hz on a robot adapter (sim, replay), with the safety checks
  sim2sim score an exported policy on a differently set-up simulation; last line: success_rate=...
  experiment  `experiment ablations`: train and evaluate the paper's ablation suite; `experiment recipes`:
              compare training recipes of the teacher at one budget; `experiment referee`: our PPO against
              rsl-rl-lib's on one preset, seed and budget (all resumable)
  report  a Markdown report with figures from evaluated runs
  pretrain  record teacher rollouts with the depth camera and train the student on them offline (T-RCr, or all)

`sparsewalk COMMAND --help` documents every option. Presets: """ + ", ".join(sorted(PRESETS))


@dataclass(frozen=True, kw_only=True)
class TrainCommand:
    """Train a policy with PPO. Checkpoints, the resolved config, metrics.jsonl and TensorBoard logs go to
    --train.run-dir. Every --preset default below can be overridden."""

    cfg: Annotated[Config, tyro.conf.arg(name="")]
    resume: bool = False
    """Continue the run in --train.run-dir exactly from its last checkpoint (iteration, optimiser,
    normalisers, RNG and env states). Only --train.max-iterations may differ from the saved config."""
    quiet: bool = False
    """Hide the progress bar."""
    algo: Literal["sparsewalk", "rsl_rl"] = "sparsewalk"
    """'sparsewalk': our PPO (every preset). 'rsl_rl': rsl-rl-lib's PPO through its OnPolicyRunner (MLP
    presets only; `pip install 'sparsewalk[rsl-rl]'`): the run dir also gets rsl_rl's model_<it>.pt, which
    --resume continues from, and a policy.pt for eval, play and export (docs/rsl_rl.md)."""


@dataclass(frozen=True, kw_only=True)
class EvalCommand:
    """Score a checkpoint on flat ground: mean |vx - cmd| over forward commands in [0.3, 1.5] m/s, mean
    |wz - cmd| over turning commands, and the fall rate. Writes JSON and Markdown reports."""

    checkpoint: str
    """Path of a checkpoint (policy.pt or checkpoint.pt) written by `sparsewalk train`."""
    preset: str | None = None
    """If given, the checkpoint must have been trained with this preset."""
    episodes: int = 256
    """Episodes to run (one robot each, run in parallel)."""
    seed: int = 1
    """Seed of the eval env (commands, noise, initial states)."""
    settle_s: float = 1.0
    """Seconds after each command change left out of the tracking errors."""
    randomize: bool = False
    """Apply the training domain randomisation (and pushes) during eval."""
    noise: bool = True
    """Add the training observation noise during eval."""
    out: str | None = None
    """Report path prefix (writes PREFIX.json and PREFIX.md, and with several terrain types or levels also
    PREFIX_matrix.png); default: eval_report (flat) or crossing_report (terrain) next to the checkpoint."""
    quiet: bool = False
    """Hide the progress bar."""
    terrain: str | None = None
    """Run the crossing eval on this tile type instead (stepping_stones, stepping_stones_high, balance_beams,
    stepping_beams, gaps, flat), or 'all' for every sparse type; last line: success_rate=... traversal_rate=...
    mev=..."""
    level: int = -1
    """Crossing eval level 0-9; -1 runs every level."""
    robots: int = 500
    """Crossing eval: robots per type and level (the paper: 500)."""
    tiles: int = 10
    """Crossing eval: randomly generated tiles the robots are spread over (the paper: 10)."""
    vx: float = 0.8
    """Crossing eval: forward velocity command [m/s]."""
    batch: bool = True
    """Crossing eval of several cells (types x levels): run them all in one batched env, the same tiles each
    with the robots split evenly over them, instead of one env per cell in turn (``--no-batch``, where each
    robot's tile is drawn at random). Faster, most of all for the depth student at a few robots a cell."""
    gt_map: bool = False
    """Crossing eval, diagnostic for a policy with a terrain reconstructor: feed its estimator the ground-truth
    H^b instead of its reconstruction (as AdaSmpl does in training), to tell reconstruction errors from policy
    errors. The report says so; the reconstruction MAE is still measured."""
    teacher_actor: str | None = None
    """Crossing eval, diagnostic for a policy with a terrain reconstructor: an ``hmap_gt`` checkpoint whose actor
    acts on this policy's reconstruction (H^b as reconstructed, H^f read off it around the feet) in place of the
    policy's own estimator and actor, to tell whether its map would carry a better actor. The report says so."""
    teacher_actor_floor: float | None = None
    """With --teacher-actor: every reconstructed cell below this (h(p) - z_base [m], at or above the teacher's
    env.obs.heightmap_floor) reads as a pit to the teacher's actor (GraftActor's floor)."""


@dataclass(frozen=True, kw_only=True)
class PlayCommand:
    """Roll a checkpoint out in one env with a fixed command and write a video, rendered offscreen with
    MuJoCo (EGL or OSMesa)."""

    checkpoint: str
    """Path of a checkpoint written by `sparsewalk train`."""
    out: str = "play.mp4"
    """Output video (.mp4 or .gif)."""
    seconds: float = 10.0
    """Length of the clip [s]."""
    vx: float = 1.0
    """Forward velocity command [m/s] for the first half of the clip."""
    yaw: float = 0.8
    """Yaw-rate command [rad/s] for the second half (with vx = 0)."""
    fps: int = 25
    """Frames per second of the video (the control runs at 50 Hz)."""
    width: int = 640
    """Frame width [px]."""
    height: int = 360
    """Frame height [px]."""
    seed: int = 0
    """Seed of the env."""
    terrain: str | None = None
    """Walk one tile of this type (e.g. stepping_stones) instead of the checkpoint's terrain; the command
    stays forward for the whole clip."""
    level: int = 0
    """Level of that tile, 0-9."""
    show: Literal["video", "depth"] = "video"
    """'video': a clip of the robot; 'depth': a PNG strip of consecutive depth frames, each beside the
    ground-truth body heightmap and the robot's pose on the tile (needs a tile: --terrain or the checkpoint's)."""
    frames: int = 8
    """--show depth: consecutive depth frames in the strip."""
    start_s: float = 1.0
    """--show depth: first frame at this time [s]."""


@dataclass(frozen=True, kw_only=True)
class TerrainCommand:
    """Generate one tile and write its picture: a top view with the edge masks shaded, and the body
    heightmap at the spawn pose. Prints the tile's parameters; the last line is sparsity=<fraction>
    edge_inner_frac=<x> edge_outer_frac=<y>: the fractions of the sparse part's foothold top area (start and
    goal platforms excluded) within 2.5 cm of a drop edge, and in the 2.5-5 cm ring."""

    type: str = "stepping_stones"
    """Tile type: stepping_stones (= stepping_stones_low), stepping_stones_high, balance_beams,
    stepping_beams, gaps or flat."""
    level: int = 9
    """Difficulty level 0-9."""
    seed: int = 0
    """Seed of the tile generator."""
    out: str = "tile.png"
    """Output PNG."""


@dataclass(frozen=True, kw_only=True)
class ExportCommand:
    """Export a checkpoint's deployable graph to ONNX, with its metadata (joint order, default pose, gains,
    scales, camera intrinsics and preprocessing, rates), and check onnxruntime against torch."""

    checkpoint: str
    """Path of a checkpoint written by `sparsewalk train`."""
    out: str = "policy.onnx"
    """Output .onnx file."""


@dataclass(frozen=True, kw_only=True)
class PretrainCommand:
    """Supervised pre-training of the depth student's terrain reconstructor (T-RCr) on recorded teacher rollouts
    (docs/model.md): an hmap_gt teacher walks every (type, level) cell with the student's depth camera on, once;
    T-RCr (``--stage reconstructor``) or the whole student but its critic (``--stage student``: the offline
    distillation, on the teacher's recorded actions) then trains on the recording for many epochs with no
    physics. Continue online with `sparsewalk train --train.init-from OUT` (and --train.teacher for distillation)."""

    teacher: str
    """The hmap_gt teacher that walks the recording (a checkpoint over the ground-truth maps)."""
    student: str = ""
    """The student whose T-RCr is trained (a checkpoint of a depth preset); empty: a new --preset student."""
    preset: str = "proposed_campaign"
    """The preset of a new student (without --student); its env and camera are the recording's."""
    out: str = "policy_pretrained.pt"
    """The slim policy written (atomically), and beside it OUT.json with the settings and every epoch's losses."""
    recording: str = ""
    """A recording file: read when it exists, else recorded and written there (empty: not kept)."""
    extra_recordings: str = ""
    """Comma-separated recordings (existing files, of the same --steps) trained on beside --recording: DAgger's
    aggregated data set."""
    levels: str = "0,1,2,3,4,5,6,7,8,9"
    """Comma-separated levels recorded, of every --types type."""
    types: str = "all"
    """Comma-separated sparse terrain types recorded ('all': the sweep's five, stones at two randomness
    settings), e.g. 'balance_beams' for more data where a student falls; the robots split evenly over the
    (type, level) cells."""
    envs: int = 500
    """Robots recorded at once, split evenly over the (type, level) cells (a multiple of their number)."""
    steps: int = 400
    """Control steps recorded per robot (50 Hz; episodes that end restart on the same tile)."""
    tiles: int = 4
    """Tiles per cell."""
    noise: float = 0.0
    """Std of the Gaussian noise added to the teacher's actions."""
    driver: str = ""
    """A depth student that drives a share of the recorded steps (DAgger); the teacher's actions are recorded."""
    driver_share: float = 0.0
    """With --driver: the probability, per env and step, that the driver's action is the one taken."""
    driver_teacher_actor: str = ""
    """With --driver: an hmap_gt checkpoint whose actor drives on the driver's reconstruction (the teacher-actor
    diagnostic of `sparsewalk eval --teacher-actor`) in place of the driver's own actor."""
    label_pair: str = ""
    """A depth student: the recorded labels are --teacher's actor on this student's reconstruction (the pair of
    `sparsewalk eval --teacher-actor`) instead of --teacher on the exact maps, a labeller whose actions depend only
    on what a depth student sees; the pair also takes the steps --driver does not. Train on it with --gt-share 0."""
    label_pair_floor: float | None = None
    """With --label-pair: every cell of the pair's reconstruction below this (h(p) - z_base [m], at or above the
    teacher's env.obs.heightmap_floor) reads as a pit to the teacher's actor (GraftActor's floor)."""
    seed: int = 7
    """Seeds the tiles, the robots and the training order (the eval's tiles are seed 1: keep away from it)."""
    stage: str = "reconstructor"
    """What trains: 'reconstructor' (T-RCr alone, on its map losses) or 'student' (every block but the critic:
    T-RCr, the estimator and the actor, on the online distillation's losses with the teacher's recorded actions;
    needs a recording written since session 20)."""
    relabel: bool = False
    """--stage student: recompute the recordings' teacher actions with --teacher first (recordings labelled by
    another teacher; about 20 s per 200,000 env steps)."""
    keep_epochs: bool = False
    """Also keep the policy after every epoch, as OUT with suffix .epochN.pt (OUT is overwritten each epoch), for
    `sparsewalk average` over a round's epochs."""
    recon_edge_weight: float = -1.0
    """T-RCr's loss weight on the map's edge cells, 1 + w (``model.recon_edge_weight``, written into OUT's
    config); -1: the student's own setting (0, the paper's unweighted loss, unless it was trained with one)."""
    val_recording: str = ""
    """A recording on other tiles (another --seed, written with --epochs 0) whose envs, all of them, give the
    held-out MAE, while every env of --recording trains; empty: 10 % of --recording's envs are held out, and they
    walk the tiles that the training envs walk too."""
    new_reconstructor: str = ""
    """Start T-RCr afresh around this depth CNN ('paper' is Table 5's, 'mid', 'fine': ``--model.depth-cnn``) and
    keep the student's other blocks, e.g. to pre-train reconstructors side by side from one start; empty: train the
    student's own T-RCr. OUT's config records the CNN: continue online with the same --model.depth-cnn."""
    gt_share: float = 0.3
    """--stage student: share of the env time lines whose estimator sees the ground-truth H^b (AdaSmpl's switch)."""
    freeze_reconstructor: bool = False
    """--stage student: T-RCr's weights do not train (the estimator, whose proprioception encoder also feeds T-RCr,
    and the actor do), e.g. on --label-pair labels, which were computed on that T-RCr's map."""
    epochs: int = 10
    """Passes over the recordings; 0: record only (needs --recording), e.g. several DAgger recordings in parallel
    before one training run over them all."""
    batch_envs: int = 32
    """Env time lines per minibatch."""
    chunk: int = 24
    """Steps of truncated BPTT per optimiser step (the rollout length of online training)."""
    lr: float = 1e-3
    lr_decay: float = 0.1
    """The learning rate falls along a cosine from --lr to this fraction of it by the last step (1: constant, as
    in session 19)."""
    threads: int = 0
    """torch, numba and physics threads (0: the defaults, every core); 1 beside a training run on 2 cores."""


@dataclass(frozen=True, kw_only=True)
class AverageCommand:
    """Average the policy weights of several checkpoints of one run (e.g. slim policy.pt files kept every
    20 iterations) into one slim checkpoint: eval, export and warm starts take it like any other."""

    checkpoints: tuple[str, ...]
    """Two or more checkpoints of the same preset and architecture."""
    out: str = "policy_avg.pt"
    """Output .pt file (written atomically)."""


@dataclass(frozen=True, kw_only=True)
class BenchPolicyCommand:
    """Time one 50 Hz tick of the exported ONNX graph (batch 1) on one core with onnxruntime.
    Last line: median_ms=<x> p99_ms=<y>."""

    onnx: str | None = None
    """An exported policy; default: export the untrained architecture of --preset to a temporary file."""
    preset: str = "proposed"
    """Architecture timed when --onnx is not given."""
    ticks: int = 2000
    """Timed ticks (after 100 warm-up ticks)."""


@dataclass(frozen=True, kw_only=True)
class BenchTrainCommand:
    """Time whole training iterations (collection plus update) of a preset, with a breakdown by stage.
    Last line: train_env_steps_per_s=<x>."""

    preset: str = "proposed"
    """Preset to train."""
    num_envs: int = 1024
    """Parallel envs."""
    iterations: int = 2
    """Timed iterations (after one warm-up iteration); medians are reported."""
    threads: int = 0
    """Physics and torch threads; 0 uses every core."""
    backend: Literal["mujoco", "warp"] = "mujoco"
    """Physics backend."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the env, heightmaps, depth, networks and rollouts run (``--train.device``)."""
    joint_minibatches: int | None = None
    """Paper model: minibatches per update that take the joint step on every loss (model.joint_minibatches;
    0 = all); None keeps the preset's."""
    epochs: int | None = None
    """PPO epochs per update (ppo.epochs); None keeps the preset's (5; the campaign trains with 3)."""
    sample_share: float | None = None
    """Share of each rollout an epoch uses (ppo.sample_share, e.g. 0.5); None keeps the preset's (1: all)."""
    map_encoder: tuple[int, ...] | None = None
    """MLP presets with heightmaps: the heightmap encoder's sizes (ppo.map_encoder, e.g. 128 64); None keeps
    the preset's (none)."""
    vs_env: bool = True
    """Also time the env alone (``bench env``'s loop, random actions, same config and heightmaps) in the same
    run, and print training's share of it."""
    teacher: str = ""
    """Paper model: time the distillation update (``--train.teacher``) from this hmap_gt checkpoint instead of
    PPO's: every minibatch steps on the action-matching MSE, the value loss and every T-RCr and estimator
    loss."""


@dataclass(frozen=True, kw_only=True)
class DeployCommand:
    """Run an exported policy at 50 Hz through the deployment runner (the same preprocessing as training,
    read from the ONNX metadata, and the safety checks) on a robot adapter: 'sim' (a second MuJoCo
    simulation set up differently from training) or 'replay' (a recorded sensor log)."""

    onnx: str
    """Exported policy (`sparsewalk export`)."""
    robot: str = "sim"
    """Adapter: 'sim' or 'replay'. A real robot needs its own adapter (see README, porting)."""
    seconds: float = 10.0
    """How long to run [s] (replay: at most the log's length)."""
    vx: float = 0.5
    """Forward velocity command [m/s]."""
    terrain: str = "flat"
    """sim: tile type (stepping_stones, stepping_stones_high, balance_beams, stepping_beams, gaps, flat)."""
    level: int = 0
    """sim: tile level 0-9."""
    seed: int = 0
    """sim: seed of the tile and of the perturbations."""
    record: str | None = None
    """sim: write the sensor log and commanded targets to this .npz (for --robot replay)."""
    log: str | None = None
    """replay: the .npz log to replay."""


@dataclass(frozen=True, kw_only=True)
class Sim2SimCommand:
    """Sim-to-sim check: the exported policy through the deployment runner on a MuJoCo simulation set up
    unlike training (2 ms step, perturbed masses and friction, a 10 ms actuator delay, depth from
    mujoco.Renderer through the trained sensor model), scored like the crossing eval. Last line:
    success_rate=<x> traversal_rate=<y>."""

    onnx: str
    """Exported policy (`sparsewalk export`)."""
    terrain: str = "stepping_stones"
    """Tile type."""
    level: int = 3
    """Tile level 0-9."""
    episodes: int = 20
    """Episodes, each on a freshly generated tile with its own perturbations."""
    vx: float = 0.8
    """Forward velocity command [m/s] (the crossing eval's)."""
    seed: int = 0
    """Seed of tiles and perturbations."""
    checkpoint: str | None = None
    """Also run the training-sim crossing eval of this checkpoint (same terrain, level and number of
    robots) and print both."""
    dt: float = 0.002
    """Physics step of the second simulation [s] (training: 0.005)."""
    delay_s: float = 0.01
    """Actuator delay [s]: joint targets reach the motors this late."""
    mass_scale: tuple[float, float] = (0.9, 1.1)
    """Each link mass is scaled by U(low, high); (1, 1) keeps the nominal masses."""
    friction: tuple[float, float] = (0.6, 1.2)
    """Friction coefficient, drawn per episode from U(low, high)."""
    depth_latency_s: float = 0.04
    """Delay from depth capture to delivery [s]."""
    depth_source: str = "renderer"
    """Depth images from mujoco.Renderer ("renderer") or, to find a renderer gap, the training ray caster
    ("raycast")."""
    out: str | None = None
    """Write OUT.json and OUT.md: the set-up, the rates and falls, and the training-sim eval with --checkpoint."""
    depth_noise: bool = True
    """Corrupt the rendered frames with the RealSense-like sensor model the policy trained with (from its
    metadata: noise, dropouts, holes, flying pixels at edges); --no-depth-noise gives clean renders."""


@dataclass(frozen=True, kw_only=True)
class BenchDeployCommand:
    """Time the whole deployment tick (preprocessing, ONNX, postprocessing) on one core, with a synthetic
    robot that serves a new 848 x 480 depth frame every 5 ticks. Last line: tick_median_ms=<x> tick_p99_ms=<y>."""

    onnx: str | None = None
    """An exported policy; default: the untrained `proposed` architecture exported to a temporary file."""
    ticks: int = 2000
    """Timed ticks (after 100 warm-up ticks)."""


@dataclass(frozen=True, kw_only=True)
class AblationsCommand:
    """Train and evaluate the paper's ablation suite (proposed and its nine comparisons) with one config and
    one budget, one run after another; finished runs are skipped and an interrupted one resumes."""

    budget: int
    """Env steps per run (rounded up to whole PPO iterations)."""
    presets: str = ",".join(SUITE_NAMES)
    """Comma-separated subset of the suite."""
    out_dir: str = "experiments/ablations"
    """Suite directory: one run dir per preset plus suite.json."""
    num_envs: int = 1024
    """Parallel envs of every run."""
    seed: int = 0
    """Seed of every run (training and eval)."""
    levels: str = "0,1,2,3,4,5,6,7,8,9"
    """Comma-separated levels of the crossing eval."""
    robots: int = 500
    """Crossing eval robots per type and level (the paper: 500)."""
    tiles: int = 10
    """Crossing eval tiles (the paper: 10)."""
    variants: int = 4
    """Training tiles per terrain type and level."""
    eval_episode_s: float = 20.0
    """Crossing eval episode length [s] (the training episode; shorter only for smoke tests)."""
    quiet: bool = False
    """Hide the progress bars."""


@dataclass(frozen=True, kw_only=True)
class RefereeCommand:
    """Train one preset twice from the same seed to the same env-step budget, once with our PPO and once with
    rsl-rl-lib's (OnPolicyRunner, needs the rsl-rl extra), evaluate both on flat ground and write the comparison
    (OUT_DIR/index.md: reward and episode length against env steps, both evals). A finished run is skipped and
    an interrupted one resumes."""

    budget: int
    """Env steps per run (rounded up to whole PPO iterations); issue 25's referee uses >= 5,000,000."""
    preset: str = "flat_blind"
    """A blind MLP preset (the flat-ground eval scores it)."""
    out_dir: str = "experiments/referee"
    """Experiment directory: sparsewalk/ and rsl_rl/ run dirs, referee.json, index.md and referee.png."""
    num_envs: int = 1024
    """Parallel envs of both runs."""
    seed: int = 0
    """Seed of both runs (the eval uses seed + 1)."""
    episodes: int = 256
    """Flat-ground eval episodes per policy."""
    eval_episode_s: float = 20.0
    """Eval episode length [s] (the training episode; shorter only for smoke tests)."""
    quiet: bool = False
    """Hide the progress bars."""


@dataclass(frozen=True, kw_only=True)
class RecipesCommand:
    """Train the teacher (hmap_gt) with each training recipe at the same env-step budget, on all four terrain
    types with the progressive curriculum, one run after another; sweep each (type x level) and write the
    comparison (OUT_DIR/index.md: mean training level per type against env steps, success matrices).
    Finished runs are skipped and an interrupted one resumes."""

    budget: int
    """Env steps per recipe (rounded up to whole PPO iterations)."""
    recipes: str = "progressive,soft,adaptive"
    """Comma-separated recipes: progressive (the paper's curriculum on the real tiles), soft (soft terrain for
    the first --soft-fraction of the budget, then the real tiles), adaptive (progressive, with the advanced
    sparse types drawn more often where they fail: --env.curriculum.adaptive-types 0.75)."""
    out_dir: str = "experiments/recipes"
    """Experiment directory: one run dir per recipe, recipes.json and index.md."""
    num_envs: int = 1024
    """Parallel envs of every run."""
    seed: int = 0
    """Seed of every run (training and eval)."""
    init_from: str = ""
    """Warm start every recipe from this policy (the same start for all)."""
    soft_fraction: float = 0.5
    """Share of the budget on soft terrain (recipe soft)."""
    levels: str = "0,1,2,3,4,5,6,7,8,9"
    """Comma-separated levels of the sweep."""
    robots: int = 100
    """Sweep robots per type and level."""
    tiles: int = 4
    """Sweep tiles per type and level."""
    eval_episode_s: float = 20.0
    """Sweep episode length [s] (shorter only for smoke tests)."""
    quiet: bool = False
    """Hide the progress bars."""


@dataclass(frozen=True, kw_only=True)
class ReportCommand:
    """Write a Markdown report (index.md with PNG figures) from training runs that have crossing evals."""

    runs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories (each with config.json, metrics.jsonl and crossing_report.json)."""
    out: str = "report"
    """Output directory."""
    views: bool = True
    """Add the reconstruction views and one GIF per terrain type of the first run with a reconstructor."""
    view_moments: int = 3
    """Moments per terrain type in the reconstruction views."""
    view_every_s: float = 1.0
    """Seconds between those moments."""
    video_s: float = 4.0
    """Length of each terrain video [s]."""
    seed: int = 0
    """Seed of the view and video rollouts."""


@dataclass(frozen=True, kw_only=True)
class InfoCommand:
    """Print a preset's policy architecture: the parameter count of every module and the input sizes."""

    preset: str = "proposed"
    """Preset to describe."""


@dataclass(frozen=True, kw_only=True)
class BenchEnvCommand:
    """Env control steps/s of the full env (observations, rewards, resets, randomisation) and of bare
    batched physics of the same model with the same threads, measured alternately in one run."""

    preset: str = "flat_blind"
    """Preset whose env is measured."""
    num_envs: int = 1024
    """Parallel envs."""
    steps: int = 100
    """Control steps per timed run."""
    repeats: int = 5
    """Timed runs of each kind; medians are reported."""
    threads: int = 0
    """Physics and torch threads; 0 uses every core."""
    terrain: str = "flat"
    """'flat', 'mixed' or a tile type; a terrain is also timed against the flat env in the same run."""
    backend: Literal["mujoco", "warp"] = "mujoco"
    """Physics backend ('warp': MuJoCo Warp on the GPU, or on Warp's CPU device without one)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the env's torch logic, heightmaps and depth run (``--train.device``)."""


@dataclass(frozen=True, kw_only=True)
class BenchHeightmapCommand:
    """Time the ground-truth heightmaps (H^b 33x17 and H^f 4x5x5 per env) for one control step."""

    num_envs: int = 1024
    """Parallel envs."""
    repeats: int = 20
    """Timed runs; the median is reported."""
    threads: int = 0
    """torch threads; 0 uses every core."""


@dataclass(frozen=True, kw_only=True)
class BenchDepthCommand:
    """Time the ray-cast depth camera on random poses over every tile type and check it against MuJoCo's
    renderer. Last line: ms_per_image=<x> agree_1cm=<fraction>."""

    num_envs: int = 1024
    """Images per timed run (one per env)."""
    repeats: int = 5
    """Timed runs; medians are reported."""
    check: int = 60
    """Images compared with mujoco.Renderer depth; 0 skips the renderer (agree_1cm=nan)."""
    threads: int = 0
    """Ray-casting (numba) and torch threads; 0 uses every core."""


def _preset_from_argv(argv: list[str]) -> str:
    for i, a in enumerate(argv):
        if a == "--preset" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--preset="):
            return a.split("=", 1)[1]
    return "flat_blind"


def _parse_train(argv: list[str]) -> TrainCommand:
    base = get_preset(_preset_from_argv(argv))
    return tyro.cli(TrainCommand, default=TrainCommand(cfg=base), args=argv, prog="sparsewalk train")


def resolve_train_config(argv: list[str]) -> Config:
    """The config that ``sparsewalk train ARGV`` would train (preset plus overrides)."""
    return _parse_train(argv).cfg


def _train(argv: list[str]) -> int:
    cmd = _parse_train(argv)
    get_preset(cmd.cfg.preset)
    if cmd.algo == "rsl_rl":
        from sparsewalk.integrations import IntegrationUnavailable

        try:  # rsl-rl-lib missing, or outside the supported versions
            from sparsewalk.integrations.rsl_rl import train_rsl_rl

            train_rsl_rl(cmd.cfg, resume=cmd.resume, quiet=cmd.quiet)
        except IntegrationUnavailable as e:
            raise ConfigError(f"--algo rsl_rl: {e}") from None
        return 0
    from sparsewalk.train import distributed
    from sparsewalk.train.trainer import make_trainer

    distributed.init_from_env()  # under torchrun: data-parallel PPO, one env batch per rank
    trainer = make_trainer(cmd.cfg, resume=cmd.resume, quiet=cmd.quiet)
    if trainer.rank == 0:
        env = trainer.env
        physics = f"{cmd.cfg.sim.backend} on {getattr(env.backend, 'device', 'cpu')}"
        caster = f"; depth caster {env.depth.caster}" if env.depth is not None else ""
        print(f"run dir: {trainer.run_dir}  iteration {trainer.iteration}/{cmd.cfg.train.max_iterations}"
              + (f"  ranks {trainer.world_size}" if trainer.world_size > 1 else "")
              + f"  physics {physics}; env and networks on {trainer.device}{caster}", file=sys.stderr)
    trainer.learn()
    if trainer.rank == 0:
        print(f"checkpoint: {trainer.run_dir / 'checkpoint.pt'}  policy: {trainer.run_dir / 'policy.pt'}")
        print(f"iterations={trainer.iteration} env_steps={trainer.env_steps} train_wall_s={trainer.wall_time:.0f}")
    return 0


def _eval(argv: list[str]) -> int:
    cmd = tyro.cli(EvalCommand, args=argv, prog="sparsewalk eval")
    if cmd.episodes <= 0:
        raise ConfigError(f"invalid value --episodes={cmd.episodes}: allowed an integer >= 1")
    if cmd.settle_s < 0:
        raise ConfigError(f"invalid value --settle-s={cmd.settle_s}: allowed >= 0")
    from sparsewalk.eval.locomotion import evaluate_locomotion, write_report
    from sparsewalk.eval.policy_io import deterministic_actor, load_policy
    from sparsewalk.train.trainer import set_threads

    set_threads(0)
    policy, cfg, payload = load_policy(cmd.checkpoint, cmd.preset)
    if cmd.terrain is not None:
        return _eval_crossing(cmd, policy, cfg)
    report = evaluate_locomotion(
        deterministic_actor(policy), cfg, episodes=cmd.episodes, seed=cmd.seed, settle_s=cmd.settle_s,
        randomize=cmd.randomize, noise=cmd.noise, progress=not cmd.quiet, checkpoint=cmd.checkpoint,
        iteration=payload["iteration"], env_steps=payload["env_steps"],
    )
    prefix = Path(cmd.out) if cmd.out else Path(cmd.checkpoint).with_name("eval_report")
    jp, mp = write_report(report, prefix)
    print(report.markdown())
    print(f"wrote {jp} and {mp}")
    print(report.last_line())
    return 0


def _eval_crossing(cmd: EvalCommand, policy, cfg: Config) -> int:
    from sparsewalk.eval.crossing import crossing_markdown, evaluate_crossing, evaluate_sweep, write_crossing
    from sparsewalk.eval.policy_io import deterministic_actor
    from sparsewalk.terrain import resolve_type

    if cmd.robots <= 0 or cmd.tiles <= 0:
        raise ConfigError("invalid crossing eval option: --robots and --tiles must be >= 1")
    if not (cmd.level == -1 or 0 <= cmd.level <= 9):
        raise ConfigError(f"invalid value --level={cmd.level}: allowed 0-9, or -1 for every level")
    from sparsewalk.config import SWEEP_TYPES

    types = list(SWEEP_TYPES) if cmd.terrain == "all" else [resolve_type(cmd.terrain)]
    levels = list(range(10)) if cmd.level == -1 else [cmd.level]
    if cmd.teacher_actor is not None and cmd.gt_map:
        raise ConfigError("invalid options: --teacher-actor and --gt-map are two diagnostics; allowed one of them")
    if cmd.teacher_actor_floor is not None and cmd.teacher_actor is None:
        raise ConfigError(f"--teacher-actor-floor {cmd.teacher_actor_floor} is the teacher-actor diagnostic's: "
                          "allowed it with --teacher-actor")
    if cmd.teacher_actor is not None:
        from sparsewalk.eval.policy_io import graft_actor

        act = graft_actor(policy, cfg, cmd.teacher_actor, cmd.teacher_actor_floor)
    else:
        try:
            act = deterministic_actor(policy, gt_map=cmd.gt_map)
        except ValueError as e:
            raise ConfigError(f"invalid option --gt-map for {cmd.checkpoint} (preset {cfg.preset!r}): {e}") from None
    cells = [(t, lv) for t in types for lv in levels]
    if cmd.batch and len(cells) > 1:
        rows = evaluate_sweep(act, cfg, cells, robots=cmd.robots, tiles=cmd.tiles, vx=cmd.vx, seed=cmd.seed,
                              progress=not cmd.quiet)
    else:
        rows = [evaluate_crossing(act, cfg, t, lv, robots=cmd.robots, tiles=cmd.tiles, vx=cmd.vx, seed=cmd.seed,
                                  progress=not cmd.quiet) for t, lv in cells]
    rows = [r | ({"map_input": "ground_truth"} if cmd.gt_map else {})
            | ({"teacher_actor": cmd.teacher_actor} if cmd.teacher_actor else {})
            | ({"teacher_actor_floor": cmd.teacher_actor_floor} if cmd.teacher_actor_floor is not None else {})
            for r in rows]
    prefix = Path(cmd.out) if cmd.out else Path(cmd.checkpoint).with_name("crossing_report")
    jp, mp = write_crossing(rows, prefix, cmd.checkpoint)
    print(crossing_markdown(rows, cmd.checkpoint))
    print(f"wrote {jp} and {mp}")
    if len({r["terrain"] for r in rows}) > 1 or len({r["level"] for r in rows}) > 1:
        from sparsewalk.eval.matrix import matrix_path, plot_matrix

        floor = "" if cmd.teacher_actor_floor is None else f", floor {cmd.teacher_actor_floor}"
        tag = (" (--gt-map)" if cmd.gt_map else f" (--teacher-actor {cmd.teacher_actor}{floor})" if cmd.teacher_actor
               else "")
        png = plot_matrix(rows, matrix_path(jp), cmd.checkpoint + tag)
        print(f"wrote {png}")
    keys = ("success_rate", "traversal_rate", "mev") + (("mae_cm",) if all("mae_cm" in x for x in rows) else ())
    r = rows[-1] if len(rows) == 1 else {k: sum(x[k] for x in rows) / len(rows) for k in keys}
    line = f"success_rate={r['success_rate']:.4f} traversal_rate={r['traversal_rate']:.4f} mev={r['mev']:.4f}"
    print(line + (f" mae_cm={r['mae_cm']:.2f}" if "mae_cm" in keys else ""))
    return 0


def _play(argv: list[str]) -> int:
    cmd = tyro.cli(PlayCommand, args=argv, prog="sparsewalk play")
    if cmd.seconds <= 0 or cmd.fps <= 0 or cmd.width <= 0 or cmd.height <= 0:
        raise ConfigError("invalid play option: --seconds, --fps, --width and --height must be > 0")
    if cmd.show == "depth":
        if Path(cmd.out).suffix.lower() != ".png":
            raise ConfigError(f"invalid value --out={cmd.out!r} with --show depth: allowed a path ending in .png")
        if cmd.frames <= 0 or cmd.start_s < 0:
            raise ConfigError("invalid play option: --frames must be >= 1 and --start-s >= 0")
        from sparsewalk.eval.play import depth_strip

        path = depth_strip(cmd.checkpoint, cmd.out, terrain=cmd.terrain, level=cmd.level, vx=cmd.vx,
                           frames=cmd.frames, start_s=cmd.start_s, seed=cmd.seed)
        print(f"wrote {path}")
        return 0
    if Path(cmd.out).suffix.lower() not in (".mp4", ".gif"):
        raise ConfigError(f"invalid value --out={cmd.out!r}: allowed a path ending in .mp4 or .gif")
    from sparsewalk.eval.play import play

    path = play(cmd.checkpoint, cmd.out, seconds=cmd.seconds, vx=cmd.vx, yaw=cmd.yaw, fps=cmd.fps,
                width=cmd.width, height=cmd.height, seed=cmd.seed, terrain=cmd.terrain, level=cmd.level)
    print(f"wrote {path}")
    return 0


def _terrain(argv: list[str]) -> int:
    cmd = tyro.cli(TerrainCommand, args=argv, prog="sparsewalk terrain")
    import numpy as np

    from sparsewalk.config import TerrainConfig
    from sparsewalk.terrain import generate
    from sparsewalk.terrain.plot import plot_tile

    layout = generate(cmd.type, cmd.level, TerrainConfig(), np.random.default_rng(cmd.seed))
    path = plot_tile(layout, cmd.out)
    print(f"tile {layout.type} level {layout.level} seed {cmd.seed}: {len(layout.boxes)} boxes, "
          f"{layout.length:.2f} x {layout.width:.2f} m, sparse x in [{layout.sparse_start:.2f}, "
          f"{layout.sparse_end:.2f}] m, grid {layout.heights.shape} at {layout.resolution} m")
    for k, v in layout.params.items():
        print(f"  {k} = {v:.4f}" if isinstance(v, float) else f"  {k} = {v}")
    from sparsewalk.terrain.world import edge_fractions

    inner, ring = edge_fractions(layout)
    print(f"wrote {path}")
    print(f"sparsity={layout.sparsity():.4f} edge_inner_frac={inner:.4f} edge_outer_frac={ring:.4f}")
    return 0


def _bench(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: sparsewalk bench {env,heightmap,depth,policy,train,deploy} [OPTIONS]\n\n  env        env vs bare-physics throughput"
              "\n  heightmap  ground-truth heightmap cost per control step"
              "\n  depth      ray-cast depth cost and agreement with MuJoCo's renderer"
              "\n  policy     one 50 Hz tick of the exported ONNX graph on one core"
              "\n  train      whole training iterations, with a breakdown by stage"
              "\n  deploy     the whole deployment tick on one core\n\n"
              "`sparsewalk bench NAME --help` documents its options.")
        return 0 if argv else 2
    what, rest = argv[0], argv[1:]
    if what == "heightmap":
        return _bench_heightmap(rest)
    if what == "depth":
        return _bench_depth(rest)
    if what == "policy":
        return _bench_policy(rest)
    if what == "train":
        return _bench_train(rest)
    if what == "deploy":
        return _bench_deploy(rest)
    if what != "env":
        raise ConfigError(f"unknown benchmark {what!r}: allowed ['env', 'heightmap', 'depth', 'policy', 'train', 'deploy']")
    cmd = tyro.cli(BenchEnvCommand, args=rest, prog="sparsewalk bench env")
    import os

    from sparsewalk.bench import bench_env, with_num_envs
    from sparsewalk.train.trainer import set_threads

    base = get_preset(cmd.preset)
    if cmd.num_envs <= 0 or cmd.steps <= 0 or cmd.repeats <= 0:
        raise ConfigError("invalid bench option: --num-envs, --steps and --repeats must be >= 1")
    cfg = with_num_envs(base, cmd.num_envs)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, nthread=cmd.threads, backend=cmd.backend),
                              train=dataclasses.replace(cfg.train, device=cmd.device))
    set_threads(cmd.threads)
    flat = None
    if cmd.terrain != "flat":
        # the flat reference: the same env on a plane, without the terrain-only sensors
        from sparsewalk.config import DepthConfig, ModelConfig

        flat = dataclasses.replace(cfg, model=ModelConfig(), env=dataclasses.replace(
            cfg.env, terrain="flat", depth=DepthConfig(), privileged_heightmaps=False, policy_heightmaps=False))
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain=cmd.terrain))
    r = bench_env(cfg, steps=cmd.steps, repeats=cmd.repeats, flat_cfg=flat)
    print(f"machine: {os.cpu_count()} cores; preset {cmd.preset}; terrain {cmd.terrain}; num_envs {cmd.num_envs}; "
          f"{cmd.repeats} runs x {cmd.steps} control steps; physics on {r['physics_device']}, env on {r['device']}")
    for name, runs in r["runs"].items():
        print(f"{name + ' runs (steps/s):':24s}" + " ".join(f"{x:.0f}" for x in runs))
    line = (f"env_steps_per_s={r['env_steps_per_s']:.0f} physics_steps_per_s={r['physics_steps_per_s']:.0f} "
            f"ratio={r['ratio']:.3f}")
    if flat is not None:
        line += f" flat_env_steps_per_s={r['flat_env_steps_per_s']:.0f} terrain_vs_flat={r['terrain_vs_flat']:.3f}"
    print(line)
    return 0


def _bench_heightmap(argv: list[str]) -> int:
    cmd = tyro.cli(BenchHeightmapCommand, args=argv, prog="sparsewalk bench heightmap")
    if cmd.num_envs <= 0 or cmd.repeats <= 0:
        raise ConfigError("invalid bench option: --num-envs and --repeats must be >= 1")
    from sparsewalk.bench import bench_heightmaps, with_num_envs
    from sparsewalk.train.trainer import set_threads

    set_threads(cmd.threads)
    cfg = with_num_envs(get_preset("hmap_gt"), cmd.num_envs)
    r = bench_heightmaps(cfg, repeats=cmd.repeats)
    print(f"num_envs {cmd.num_envs}; {r['points_per_env']} points per env; median of {cmd.repeats}")
    print(f"heightmap_ms_per_step={r['ms_per_step']:.2f}")
    return 0


def _bench_depth(argv: list[str]) -> int:
    cmd = tyro.cli(BenchDepthCommand, args=argv, prog="sparsewalk bench depth")
    if cmd.num_envs <= 0 or cmd.repeats <= 0 or cmd.check < 0:
        raise ConfigError("invalid bench option: --num-envs and --repeats must be >= 1, --check >= 0")
    import os

    from sparsewalk.bench import bench_depth
    from sparsewalk.train.trainer import set_threads

    set_threads(cmd.threads)
    if cmd.threads:
        import numba

        numba.set_num_threads(cmd.threads)
    cfg = get_preset("hmap_gt")
    r = bench_depth(cfg, cmd.num_envs, repeats=cmd.repeats, check=cmd.check)
    dc = cfg.env.depth
    print(f"machine: {os.cpu_count()} cores; {dc.height}x{dc.width} px, {dc.hfov_deg:g}x{dc.vfov_deg:g} deg; "
          f"{cmd.num_envs} images per run, random poses and joints on every tile type; median of {cmd.repeats}")
    print("ms per image (runs): " + " ".join(f"{x:.3f}" for x in r["runs"]))
    print(f"without the robot's own geoms: {r['ms_per_image_no_robot']:.3f} ms per image")
    print(f"at {dc.rate_hz:g} Hz (a frame every {r['frame_period_steps']} control steps): "
          f"{r['ms_per_env_step']:.3f} ms per env control step, {r['ms_per_control_step']:.1f} ms per control step "
          f"of {cmd.num_envs} envs")
    if r["checked_images"]:
        print(f"agreement with mujoco.Renderer: {r['checked_images']} images, {r['pixels']} px each; the renderer "
              f"({os.environ.get('MUJOCO_GL')}) takes {r['renderer_ms_per_image']:.3f} ms per image, one at a time")
    if "warp_ms_per_image" in r:
        print(f"the Warp kernel (--env.depth.caster warp) on {r['warp_device']}: {r['warp_ms_per_image']:.3f} ms per "
              "image")
    print(f"ms_per_image={r['ms_per_image']:.3f} agree_1cm={r['agree_1cm']:.4f}")
    return 0


def _average(argv: list[str]) -> int:
    cmd = tyro.cli(AverageCommand, args=argv, prog="sparsewalk average")
    from sparsewalk.train import checkpoint as ckpt

    if Path(cmd.out).suffix != ".pt":
        raise ConfigError(f"invalid value --out={cmd.out!r}: allowed a path ending in .pt")
    payload = ckpt.average_policies(list(cmd.checkpoints))
    ckpt.save(Path(cmd.out), payload)
    its = ", ".join(str(a["iteration"]) for a in payload["averaged_from"])
    print(f"wrote {cmd.out}: the mean of {len(cmd.checkpoints)} policies (iterations {its})")
    return 0


def _pretrain(argv: list[str]) -> int:
    cmd = tyro.cli(PretrainCommand, args=argv, prog="sparsewalk pretrain")
    import torch

    from sparsewalk.train.pretrain import run_pretrain

    for name in ("envs", "steps", "tiles", "batch_envs", "chunk"):
        if getattr(cmd, name) < 1:
            raise ConfigError(f"invalid value --{name.replace('_', '-')}={getattr(cmd, name)}: allowed an integer >= 1")
    if cmd.epochs < 0 or (cmd.epochs == 0 and not cmd.recording):
        raise ConfigError(f"invalid value --epochs={cmd.epochs}: allowed an integer >= 1, or 0 (record only) with "
                          "--recording FILE to keep the recording")
    if (cmd.noise < 0 or cmd.lr <= 0 or cmd.threads < 0 or not 0 < cmd.lr_decay <= 1 or not 0 <= cmd.gt_share <= 1
            or not 0 <= cmd.driver_share <= 1 or not (cmd.recon_edge_weight == -1 or cmd.recon_edge_weight >= 0)):
        raise ConfigError(f"invalid pretrain option (--noise {cmd.noise}, --lr {cmd.lr}, --lr-decay {cmd.lr_decay}, "
                          f"--gt-share {cmd.gt_share}, --driver-share {cmd.driver_share}, --threads {cmd.threads}, "
                          f"--recon-edge-weight {cmd.recon_edge_weight}): allowed --noise >= 0, --lr > 0, "
                          "0 < --lr-decay <= 1, 0 <= --gt-share <= 1, 0 <= --driver-share <= 1, --threads >= 0, "
                          "--recon-edge-weight >= 0 or -1")
    if cmd.threads:
        torch.set_num_threads(cmd.threads)
        # numba's pool (the depth renderer, the heightmaps) too: its idle workers spin on a shared core
        os.environ.setdefault("NUMBA_NUM_THREADS", str(cmd.threads))
    info = run_pretrain(teacher=cmd.teacher, student=cmd.student, preset=cmd.preset, out=cmd.out,
                        recording=cmd.recording, levels=_levels(cmd.levels), types=_sweep_types(cmd.types),
                        envs=cmd.envs, steps=cmd.steps,
                        tiles=cmd.tiles, noise=cmd.noise, seed=cmd.seed, stage=cmd.stage, epochs=cmd.epochs,
                        batch_envs=cmd.batch_envs, chunk=cmd.chunk, lr=cmd.lr, lr_decay=cmd.lr_decay,
                        gt_share=cmd.gt_share, driver=cmd.driver, driver_share=cmd.driver_share,
                        driver_teacher_actor=cmd.driver_teacher_actor, label_pair=cmd.label_pair,
                        label_pair_floor=cmd.label_pair_floor,
                        freeze_reconstructor=cmd.freeze_reconstructor, threads=cmd.threads,
                        relabel=cmd.relabel, keep_epochs=cmd.keep_epochs,
                        recon_edge_weight=None if cmd.recon_edge_weight == -1 else cmd.recon_edge_weight,
                        new_reconstructor=cmd.new_reconstructor,
                        val_recording=str(Path(cmd.val_recording).expanduser()) if cmd.val_recording else "",
                        extra_recordings=tuple(str(Path(p).expanduser()) for p in cmd.extra_recordings.split(",")
                                               if p))
    if not cmd.epochs:
        print(f"wrote {cmd.recording} ({info['recorded_env_steps']:,} env steps; --epochs 0: nothing trained)")
        return 0
    last = info["rows"][-1]
    print(f"wrote {cmd.out} ({info['recorded_env_steps']:,} env steps recorded, {cmd.epochs} epochs)")
    if "val_mae" in last:
        print(f"val_mae_cm={100 * last['val_mae']:.2f}"
              + (f" val_action_mse={last['val_action_mse']:.4f}" if "val_action_mse" in last else ""))
    return 0


def _export(argv: list[str]) -> int:
    cmd = tyro.cli(ExportCommand, args=argv, prog="sparsewalk export")
    if Path(cmd.out).suffix.lower() != ".onnx":
        raise ConfigError(f"invalid value --out={cmd.out!r}: allowed a path ending in .onnx")
    from sparsewalk.deploy.export import export_onnx, max_abs_difference
    from sparsewalk.eval.policy_io import load_policy

    policy, cfg, _ = load_policy(cmd.checkpoint)
    try:
        path = export_onnx(policy, cfg, cmd.out)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    diff = max_abs_difference(policy, cfg, path)
    print(f"wrote {path} (preset {cfg.preset}); onnxruntime vs torch over 5 recurrent steps: max abs diff {diff:.2e}")
    return 0


def _with_teacher_map_view(cfg, teacher: str):
    """``cfg`` with the student's maps reading pits as the teacher's did (env.obs.heightmap_floor and
    heightmap_pit_value, which a distillation requires equal; the campaign teacher's differ from the preset's)."""
    from sparsewalk.train.checkpoint import load

    t = load(teacher)["config_obj"].env.obs  # the config alone: the trainer builds the teacher itself
    o = cfg.env.obs
    if (t.heightmap_floor, t.heightmap_pit_value) == (o.heightmap_floor, o.heightmap_pit_value):
        return cfg
    print(f"the student's maps read pits as the teacher's: env.obs.heightmap_floor {t.heightmap_floor}, "
          f"heightmap_pit_value {t.heightmap_pit_value}", flush=True)
    obs = dataclasses.replace(o, heightmap_floor=t.heightmap_floor, heightmap_pit_value=t.heightmap_pit_value)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, obs=obs))


def _bench_train(argv: list[str]) -> int:
    cmd = tyro.cli(BenchTrainCommand, args=argv, prog="sparsewalk bench train")
    if cmd.num_envs <= 0 or cmd.iterations <= 0:
        raise ConfigError("invalid bench option: --num-envs and --iterations must be >= 1")
    import os

    from sparsewalk.bench import bench_train, with_num_envs
    from sparsewalk.train.trainer import set_threads

    cfg = with_num_envs(get_preset(cmd.preset), cmd.num_envs)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, nthread=cmd.threads, backend=cmd.backend),
                              train=dataclasses.replace(cfg.train, torch_threads=cmd.threads, device=cmd.device))
    if cmd.joint_minibatches is not None:
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, joint_minibatches=cmd.joint_minibatches))
    if cmd.epochs is not None:
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, epochs=cmd.epochs))
    if cmd.sample_share is not None:
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, sample_share=cmd.sample_share))
    if cmd.teacher:
        if cfg.model.kind != "paper":
            raise ConfigError(f"invalid --teacher for preset {cmd.preset!r}: distillation trains the paper's "
                              "model; allowed with preset 'proposed' (or its ablations)")
        if not Path(cmd.teacher).is_file():
            raise ConfigError(f"invalid --teacher {cmd.teacher!r}: no such file (an hmap_gt policy.pt, e.g. "
                              "checkpoints/hmap_gt/policy.pt)")
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, teacher=cmd.teacher))
        cfg = _with_teacher_map_view(cfg, cmd.teacher)
    if cmd.map_encoder is not None:
        if cfg.model.kind != "mlp" or not cfg.env.policy_heightmaps:
            raise ConfigError(f"invalid --map-encoder for preset {cmd.preset!r}: it encodes the heightmap inputs "
                              "of an MLP policy; allowed with preset 'hmap_gt'")
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, map_encoder=tuple(cmd.map_encoder)))
    set_threads(cmd.threads)

    def progress(k: int, total: int, warm_up: bool, stats: dict) -> None:  # a run cut short still tells its trend
        s = stats["time/collect_s"] + stats["time/update_s"]
        print(f"iteration {k + 1}/{total}{' (warm-up)' if warm_up else ''}: {s:.2f} s, "
              f"{stats['perf/env_steps_per_s']:.0f} env steps/s, mean step reward {stats['collect/step_reward']:.4f}",
              flush=True)

    r = bench_train(cfg, iterations=cmd.iterations, progress=progress)
    it = r["collect_s"] + r["update_s"]
    joint = (f"; joint steps per update {cfg.model.joint_minibatches or cfg.ppo.epochs * cfg.ppo.minibatches} of "
             f"{cfg.ppo.epochs * cfg.ppo.minibatches}" if cfg.model.kind == "paper" else "")
    enc = f"; map encoder {list(cfg.ppo.map_encoder)}" if cfg.ppo.map_encoder else ""
    enc += f"; sample share {cfg.ppo.sample_share:g}" if cfg.ppo.sample_share != 1 else ""
    enc += f"; distillation from {cmd.teacher}" if cmd.teacher else ""
    print(f"machine: {os.cpu_count()} cores; preset {cmd.preset}; num_envs {cmd.num_envs}; "
          f"{r['steps_per_iteration']} env steps per iteration; median of {r['iterations']} iterations{joint}; "
          f"{cfg.ppo.epochs} epochs x {cfg.ppo.minibatches} minibatches{enc}; on {r['device']}")
    print(f"iteration {it:.2f} s = collection {r['collect_s']:.2f} s (env steps {r['env_step_s']:.2f} s, of which "
          f"depth {r['depth_s']:.2f} s; policy and bookkeeping {r['policy_s']:.2f} s) + update {r['update_s']:.2f} s")
    if cmd.vs_env:
        from sparsewalk.bench import bench_env

        e = bench_env(cfg, steps=48, repeats=3)
        print(f"env alone (same config, random actions, median of 3 x 48 steps): {e['env_steps_per_s']:.0f} env "
              f"steps/s; training runs at {r['train_env_steps_per_s'] / e['env_steps_per_s']:.2f} of it")
    print("mean step reward per iteration (warm-up first): " + " ".join(f"{x:.4f}" for x in r["rewards"]))
    print(f"train_env_steps_per_s={r['train_env_steps_per_s']:.0f}")
    return 0


def _bench_policy(argv: list[str]) -> int:
    cmd = tyro.cli(BenchPolicyCommand, args=argv, prog="sparsewalk bench policy")
    if cmd.ticks <= 0:
        raise ConfigError("invalid bench option: --ticks must be >= 1")
    import tempfile

    from sparsewalk.deploy.runtime import time_ticks

    path = cmd.onnx
    tmp = None
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = _export_untrained(cmd.preset, Path(tmp.name) / "policy.onnx")
    r = time_ticks(path, cmd.ticks)
    print(f"{path}: {cmd.ticks} ticks of batch 1 on one core (onnxruntime, 1 thread)")
    print(f"tick ms: median {r['median_ms']:.3f}, p90 {r['p90_ms']:.3f}, p99 {r['p99_ms']:.3f}, max {r['max_ms']:.3f}")
    print(f"median_ms={r['median_ms']:.3f} p99_ms={r['p99_ms']:.3f}")
    if tmp is not None:
        tmp.cleanup()
    return 0


def _deploy(argv: list[str]) -> int:
    cmd = tyro.cli(DeployCommand, args=argv, prog="sparsewalk deploy")
    from sparsewalk.deploy.runner import PolicyRunner, load_graph

    if cmd.robot not in ("sim", "replay"):
        raise ConfigError(f"unknown robot adapter {cmd.robot!r}: allowed ['sim', 'replay'] (a real robot needs "
                          "its own RobotInterface adapter; see the README section on porting)")
    if cmd.seconds <= 0:
        raise ConfigError("invalid deploy option: --seconds must be > 0")
    _, meta = load_graph(cmd.onnx)
    if cmd.robot == "replay":
        from sparsewalk.deploy.adapters import ReplayRobot

        if not cmd.log:
            raise ConfigError("--robot replay needs --log LOG.npz (record one with --robot sim --record LOG.npz)")
        try:
            robot = ReplayRobot(cmd.log)
        except FileNotFoundError as e:
            raise ConfigError(str(e)) from None
        runner = PolicyRunner(cmd.onnx, robot, command=(cmd.vx, 0.0, 0.0))
        n = 0
        while not robot.done and n * (1.0 / meta["control_hz"]) < cmd.seconds:
            res = runner.tick()
            n += 1
            if res.stopped:
                print(f"stopped: {res.reason}")
                break
        print(f"replayed {n} ticks; wrote {len(robot.targets)} targets")
        return 0
    import numpy as np

    from sparsewalk.config import TerrainConfig
    from sparsewalk.deploy.adapters import RecordingRobot, SimRobot
    from sparsewalk.terrain.generators import generate, resolve_type

    layout = generate(resolve_type(cmd.terrain), cmd.level, TerrainConfig(), np.random.default_rng(cmd.seed))
    sim = SimRobot(layout, meta, seed=cmd.seed)
    robot = RecordingRobot(sim) if cmd.record else sim
    runner = PolicyRunner(cmd.onnx, robot, command=(cmd.vx, 0.0, 0.0))
    results = runner.run(cmd.seconds)
    stopped = results[-1].stopped if results else False
    print(f"ran {len(results)} ticks on {layout.type} L{cmd.level}: base x {sim.data.qpos[0]:.2f} m (start "
          f"{layout.spawn[0]:.2f}), {'stopped: ' + results[-1].reason if stopped else 'no safety stop'}")
    if cmd.record:
        print(f"wrote {robot.save(cmd.record)}")
    sim.close()
    return 0


def _sim2sim(argv: list[str]) -> int:
    cmd = tyro.cli(Sim2SimCommand, args=argv, prog="sparsewalk sim2sim")
    if cmd.episodes <= 0 or not 0 <= cmd.level <= 9:
        raise ConfigError("invalid sim2sim option: --episodes must be >= 1 and --level 0-9")
    from sparsewalk.deploy.sim2sim import falls_text, sim2sim, write_sim2sim

    r = sim2sim(cmd.onnx, cmd.terrain, cmd.level, episodes=cmd.episodes, seed=cmd.seed, vx=cmd.vx, dt=cmd.dt,
                delay_s=cmd.delay_s, mass_scale=cmd.mass_scale, friction=cmd.friction,
                depth_latency_s=cmd.depth_latency_s, depth_source=cmd.depth_source,
                depth_noise=cmd.depth_noise)
    why = falls_text(r)
    print(f"sim2sim {r['terrain']} L{r['level']}: {r['episodes']} episodes ({r['setup']}); falls {r['falls']}"
          f"{f' ({why})' if why else ''}, safety stops {r['safety_stops']}")
    t = None
    if cmd.checkpoint and r["terrain"] == "flat":
        print("training-sim crossing eval: not available for the flat tile type (use a sparse type)")
    elif cmd.checkpoint:
        from sparsewalk.eval.crossing import evaluate_crossing
        from sparsewalk.eval.policy_io import deterministic_actor, load_policy

        policy, cfg, _ = load_policy(cmd.checkpoint)
        t = evaluate_crossing(deterministic_actor(policy), cfg, r["terrain"], cmd.level, robots=cmd.episodes,
                              tiles=min(10, cmd.episodes), vx=cmd.vx, seed=cmd.seed + 1)
        print(f"training sim, same checkpoint: success_rate={t['success_rate']:.4f} "
              f"traversal_rate={t['traversal_rate']:.4f} ({cmd.episodes} robots)")
    if cmd.out:
        t_row = None if t is None else {k: v for k, v in t.items() if k != "per_tile"}
        paths = write_sim2sim(r, cmd.out, cmd.onnx, t_row, cmd.checkpoint if t is not None else None)
        print(f"wrote {paths[0]} and {paths[1]}")
    print(f"success_rate={r['success_rate']:.4f} traversal_rate={r['traversal_rate']:.4f}")
    return 0


def _bench_deploy(argv: list[str]) -> int:
    cmd = tyro.cli(BenchDeployCommand, args=argv, prog="sparsewalk bench deploy")
    if cmd.ticks <= 0:
        raise ConfigError("invalid bench option: --ticks must be >= 1")
    import tempfile

    from sparsewalk.bench import bench_deploy

    tmp = None
    path = cmd.onnx
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = _export_untrained("proposed", Path(tmp.name) / "policy.onnx")
    r = bench_deploy(path, cmd.ticks)
    print(f"{path}: {cmd.ticks} ticks on one core (read, o_t, depth crop/resize/normalise every 5th tick, ONNX, "
          "safety, write)")
    print(f"tick ms: median {r['median_ms']:.3f}, p90 {r['p90_ms']:.3f}, p99 {r['p99_ms']:.3f}, max {r['max_ms']:.3f}")
    print(f"tick_median_ms={r['median_ms']:.3f} tick_p99_ms={r['p99_ms']:.3f}")
    if tmp is not None:
        tmp.cleanup()
    return 0


def _export_untrained(preset: str, out: Path) -> Path:
    from sparsewalk.deploy.export import export_onnx
    from sparsewalk.models.paper import PaperPolicy

    cfg = get_preset(preset)
    if cfg.model.kind != "paper":
        raise ConfigError(f"this benchmark times the paper model's graph; preset {preset!r} is {cfg.model.kind!r}: "
                          "pass --onnx or a paper preset (e.g. proposed)")
    return export_onnx(PaperPolicy.from_config(cfg), cfg, out)


def _sweep_types(text: str) -> tuple[str, ...]:
    """--types: 'all' (the sweep's five sparse types) or comma-separated names of them (aliases resolved)."""
    from sparsewalk.config import SWEEP_TYPES
    from sparsewalk.terrain import resolve_type

    if text == "all":
        return SWEEP_TYPES
    types = tuple(dict.fromkeys(resolve_type(t.strip()) for t in text.split(",") if t.strip()))
    if not types or any(t not in SWEEP_TYPES for t in types):
        raise ConfigError(f"invalid --types {text!r}: allowed 'all' or comma-separated names of "
                          f"{', '.join(SWEEP_TYPES)}")
    return types


def _levels(text: str) -> tuple[int, ...]:
    try:
        levels = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"invalid --levels {text!r}: allowed comma-separated integers 0-9") from None
    if not levels or any(not 0 <= lv <= 9 for lv in levels):
        raise ConfigError(f"invalid --levels {text!r}: allowed comma-separated integers 0-9")
    return levels


def _recipes(argv: list[str]) -> int:
    cmd = tyro.cli(RecipesCommand, args=argv, prog="sparsewalk experiment recipes")
    from sparsewalk.experiments import RECIPES, RecipeSettings, run_recipes

    recipes = tuple(r.strip() for r in cmd.recipes.split(",") if r.strip())
    if not recipes or any(r not in RECIPES for r in recipes):
        raise ConfigError(f"invalid --recipes {cmd.recipes!r}: allowed a comma-separated subset of {list(RECIPES)}")
    if cmd.budget <= 0 or cmd.num_envs <= 0 or cmd.robots <= 0 or cmd.tiles <= 0 or cmd.eval_episode_s <= 0:
        raise ConfigError("invalid recipes option: --budget, --num-envs, --robots, --tiles and --eval-episode-s "
                          "must be > 0")
    settings = RecipeSettings(cmd.budget, cmd.num_envs, cmd.seed, _levels(cmd.levels), cmd.robots, cmd.tiles,
                              cmd.init_from, cmd.soft_fraction, eval_episode_s=cmd.eval_episode_s)
    done = run_recipes(cmd.out_dir, settings, recipes, quiet=cmd.quiet)
    print(f"{len(done)} recipes done in {cmd.out_dir}; comparison: {Path(cmd.out_dir) / 'index.md'}")
    return 0


def _referee(argv: list[str]) -> int:
    cmd = tyro.cli(RefereeCommand, args=argv, prog="sparsewalk experiment referee")
    from sparsewalk.experiments import RefereeSettings, run_referee

    if cmd.budget <= 0 or cmd.num_envs <= 0 or cmd.episodes <= 0 or cmd.eval_episode_s <= 0:
        raise ConfigError("invalid referee option: --budget, --num-envs, --episodes and --eval-episode-s must be > 0")
    settings = RefereeSettings(cmd.budget, cmd.preset, cmd.num_envs, cmd.seed, cmd.episodes, cmd.eval_episode_s)
    path = run_referee(cmd.out_dir, settings, quiet=cmd.quiet)
    print(f"referee done in {cmd.out_dir}; comparison: {path}")
    return 0


def _experiment(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: sparsewalk experiment {ablations,recipes,referee} --budget ENV_STEPS [OPTIONS]\n\n"
              "`sparsewalk experiment ablations --help`, `... recipes --help` and `... referee --help` document "
              "their options.")
        return 0 if argv else 2
    if argv[0] == "recipes":
        return _recipes(argv[1:])
    if argv[0] == "referee":
        return _referee(argv[1:])
    if argv[0] != "ablations":
        raise ConfigError(f"unknown experiment {argv[0]!r}: allowed ['ablations', 'recipes', 'referee']")
    cmd = tyro.cli(AblationsCommand, args=argv[1:], prog="sparsewalk experiment ablations")
    from sparsewalk.experiments import SUITE, SuiteSettings, run_suite

    presets = tuple(p.strip() for p in cmd.presets.split(",") if p.strip())
    unknown = [p for p in presets if p not in SUITE]
    if unknown or not presets:
        raise ConfigError(f"invalid --presets {cmd.presets!r}: allowed a comma-separated subset of {list(SUITE)}")
    levels = _levels(cmd.levels)
    if cmd.budget <= 0 or cmd.num_envs <= 0 or cmd.robots <= 0 \
            or cmd.tiles <= 0:
        raise ConfigError("invalid ablations option: --levels 0-9, --budget, --num-envs, --robots and --tiles >= 1")
    if cmd.variants <= 0 or cmd.eval_episode_s <= 0:
        raise ConfigError("invalid ablations option: --variants must be >= 1 and --eval-episode-s > 0")
    settings = SuiteSettings(cmd.budget, cmd.num_envs, cmd.seed, levels, cmd.robots, cmd.tiles, cmd.variants,
                             cmd.eval_episode_s)
    done = run_suite(cmd.out_dir, settings, presets, quiet=cmd.quiet)
    print(f"{len(done)} runs done in {cmd.out_dir}; report: sparsewalk report {' '.join(str(d) for d in done)} "
          "--out report")
    return 0


def _report(argv: list[str]) -> int:
    cmd = tyro.cli(ReportCommand, args=argv, prog="sparsewalk report")
    from sparsewalk.experiments import write_report

    if cmd.view_moments < 1 or cmd.view_every_s <= 0 or cmd.video_s <= 0:
        raise ConfigError(f"report: --view-moments must be >= 1 and --view-every-s, --video-s > 0 (got "
                          f"{cmd.view_moments}, {cmd.view_every_s}, {cmd.video_s})")
    print(f"wrote {write_report(list(cmd.runs), cmd.out, cmd.views, cmd.view_moments, cmd.view_every_s, cmd.video_s, cmd.seed)}")
    return 0


def _info(argv: list[str]) -> int:
    cmd = tyro.cli(InfoCommand, args=argv, prog="sparsewalk info")
    from sparsewalk.env.observations import obs_dims

    cfg = get_preset(cmd.preset)
    actor_dim, critic_dim = obs_dims(cfg.env)
    if cfg.model.kind == "paper":
        from sparsewalk.models.paper import PaperPolicy

        dc = cfg.env.depth
        policy = PaperPolicy.from_config(cfg)
        blocks = policy.modules_by_block()
        inputs = (f"depth {dc.frames}x{dc.height}x{dc.width}" if dc.enabled else "no depth") + \
            f", o^H1 {actor_dim}, critic [o_t, s_t] {critic_dim}; map source: {cfg.model.map_source}"
    else:
        from sparsewalk.algo.actor_critic import MapEncodedMLP, actor_critic_for

        policy = actor_critic_for(cfg, actor_dim, critic_dim)
        blocks = {}
        for name, net in (("actor", policy.actor), ("critic", policy.critic)):
            if isinstance(net, MapEncodedMLP):
                blocks |= {f"{name} map encoder": net.encoder, f"{name} MLP": net.head}
            else:
                blocks[f"{name} MLP"] = net
        inputs = f"actor {actor_dim}, critic {critic_dim}"
    print(f"preset {cmd.preset} ({cfg.model.kind} model): inputs {inputs}")
    width = max(len(k) for k in [*blocks, "total (with the action std)"]) + 2
    for name, mod in blocks.items():
        print(f"  {name:<{width}s}{sum(q.numel() for q in mod.parameters()):>10,d}")
    total = sum(q.numel() for q in policy.parameters())
    print(f"  {'total (with the action std)':<{width}s}{total:>10,d}")
    print(f"parameters={total}")
    return 0


COMMANDS = {"train": _train, "eval": _eval, "play": _play, "bench": _bench, "terrain": _terrain, "info": _info,
            "export": _export, "average": _average, "deploy": _deploy, "sim2sim": _sim2sim, "experiment": _experiment,
            "report": _report, "pretrain": _pretrain}


def share_cores_quietly(argv: list[str] = ()) -> None:
    """With OMP_NUM_THREADS set (the cores are shared, e.g. an eval beside a training run), make idle OpenMP
    workers sleep rather than spin (OMP_WAIT_POLICY=PASSIVE, unless set). Some parallel regions start a team
    whatever the thread settings, and on the 2-core host its spinning worker took half a core: a depth-student
    sweep beside a teacher sweep ran at 6.8 s per step, and at 1.1 with PASSIVE (docs/model.md). A thread count on
    the command line (``--threads N``, ``--train.torch-threads N``) sets OMP_NUM_THREADS when it is unset: two
    ``pretrain --threads 1`` recordings side by side ran at 2.85 s per step without it and 0.55 with it (session
    41). It only takes effect before torch is first imported."""
    argv = list(argv)
    for i, a in enumerate(argv):
        flag, eq, n = a.partition("=")
        if flag in ("--threads", "--train.torch-threads"):
            n = n if eq else argv[i + 1] if i + 1 < len(argv) else ""
            if n.isdigit() and int(n) > 0:
                os.environ.setdefault("OMP_NUM_THREADS", n)
    if os.environ.get("OMP_NUM_THREADS") and "OMP_WAIT_POLICY" not in os.environ:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # the thread count only matters before torch loads: not for a caller that has it already (e.g. the tests)
    share_cores_quietly(argv if "torch" not in sys.modules else ())
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"sparsewalk: unknown command {name!r}: allowed {sorted(COMMANDS)}", file=sys.stderr)
        return 2
    from sparsewalk.train.checkpoint import CheckpointError

    from sparsewalk.deploy.runner import DeployError
    from sparsewalk.train.trainer import TrainingDiverged

    try:
        return COMMANDS[name](rest)
    except (ConfigError, CheckpointError, DeployError) as e:
        print(f"sparsewalk {name}: error: {e}", file=sys.stderr)
        return 2
    except TrainingDiverged as e:
        print(f"sparsewalk {name}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
