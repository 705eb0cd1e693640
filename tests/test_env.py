"""The batched env: shapes, commands, observations, rewards, terminations and determinism."""

import dataclasses

import pytest
import torch

from sparsewalk.config import CommandConfig, RewardConfig
from sparsewalk.env import LocomotionEnv
from sparsewalk.env.commands import sample_commands
from sparsewalk.env.rewards import REWARD_FUNCTIONS, compute_rewards, reward_table
from sparsewalk.env.state import RobotState


def test_commands_follow_the_paper():
    c = sample_commands(20000, CommandConfig(), torch.Generator().manual_seed(0))
    vx, vy, yaw = c.unbind(-1)
    assert torch.all(vy == 0)
    assert torch.all((vx == 0) | ((vx >= 0.3) & (vx <= 1.5)))
    assert torch.all(yaw[vx > 0] == 0)
    turning = yaw[vx == 0]
    assert turning.abs().max() <= 1.2 and turning.abs().max() > 1.1
    assert 0.17 < (vx == 0).float().mean() < 0.23  # P(U(0,1.5) < 0.3) = 0.2


def test_heading_command_steers_forward_commands_back_to_plus_x(tiny_cfg):
    cfg = dataclasses.replace(tiny_cfg, env=dataclasses.replace(
        tiny_cfg.env, num_envs=4, commands=dataclasses.replace(tiny_cfg.env.commands, heading_gain=2.0)))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    qpos = env.backend.qpos.clone()
    yaw0 = torch.tensor([0.3, -0.4, 1.0, 0.2], dtype=qpos.dtype)
    qpos[:, 3:7] = torch.stack([torch.cos(yaw0 / 2), 0 * yaw0, 0 * yaw0, torch.sin(yaw0 / 2)], -1)
    env.backend.set_state(torch.arange(4), qpos, env.backend.qvel.clone())
    env.commands[:] = torch.tensor([[0.8, 0.0, 0.0]] * 3 + [[0.0, 0.0, 0.7]])  # env 3 turns in place
    env.step(torch.zeros(4, 12))
    yaw = env.state.rpy[:, 2]
    want = (-2.0 * yaw).clamp(-1.2, 1.2)
    torch.testing.assert_close(env.commands[:3, 2], want[:3])
    assert env.commands[2, 2] == pytest.approx(-1.2)  # clipped to the yaw-rate range
    assert env.commands[3, 2] == pytest.approx(0.7)  # a turning command is left alone
    assert float(env.commands[0, 0]) == pytest.approx(0.8)
    env.close()
    with pytest.raises(Exception, match="heading_gain"):
        CommandConfig(heading_gain=-1.0)


def test_observation_shapes_and_layout(tiny_cfg):
    env = LocomotionEnv(tiny_cfg, seed=0)
    obs = env.reset()
    assert obs["policy"].shape == (8, 10 * 45)
    assert obs["critic"].shape == (8, 45 + 7)
    res = env.step(torch.zeros(8, 12))
    o = res.obs["critic"][:, :45]
    s = env.state
    torch.testing.assert_close(o[:, 0:3], s.ang_vel * 0.25)
    torch.testing.assert_close(o[:, 3:6], s.gravity)
    torch.testing.assert_close(o[:, 6:9], s.commands * torch.tensor([2.0, 2.0, 0.25]))
    torch.testing.assert_close(o[:, 9:21], s.dof_pos - env.default_pose)
    torch.testing.assert_close(o[:, 21:33], s.dof_vel * 0.05)
    torch.testing.assert_close(o[:, 33:45], torch.zeros(8, 12))
    torch.testing.assert_close(res.obs["critic"][:, 45:48], s.lin_vel * 2.0)
    # history: the newest frame is last, and frames are noisy versions of o_t
    newest = res.obs["policy"].view(8, 10, 45)[:, -1]
    assert (newest - o).abs().max() < 1.5 * 0.05 + 1e-6
    env.close()


def _state(**over):
    n = 2
    z3, z12 = torch.zeros(n, 3), torch.zeros(n, 12)
    base = dict(base_pos=z3, base_quat=torch.tensor([[1.0, 0, 0, 0]] * n), lin_vel=z3, ang_vel=z3,
                gravity=torch.tensor([[0.0, 0, -1]] * n), rpy=z3, dof_pos=z12, dof_vel=z12, dof_acc=z12,
                torques=z12, foot_force=torch.zeros(n, 4, 3), leg_force=torch.zeros(n, 8, 3),
                torso_contact=torch.zeros(n, dtype=torch.bool), commands=z3, actions=z12, last_actions=z12,
                last_last_actions=z12, default_pose=torch.zeros(12), foot_contact=torch.zeros(n, 4, dtype=torch.bool),
                foot_pos=torch.zeros(n, 4, 3), feet_edge=torch.zeros(n, 4))
    base.update(over)
    return RobotState(**base)


def test_reward_terms_on_a_known_state():
    cfg = RewardConfig()
    s = _state(lin_vel=torch.tensor([[1.5, 0.0, 0.1], [0.5, 0.2, 0.0]]),
               commands=torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
               torques=torch.full((2, 12), 2.0), dof_vel=torch.full((2, 12), 0.5),
               actions=torch.ones(2, 12), last_actions=torch.zeros(2, 12))
    lvt = REWARD_FUNCTIONS["lin_vel_tracking"](s, cfg)
    # env 0 is faster than commanded: no penalty; env 1: ((0.5-1)^2 + 0.2^2)/0.25 = 1.16
    torch.testing.assert_close(lvt, torch.tensor([1.0, torch.exp(torch.tensor(-1.16)).item()]))
    torch.testing.assert_close(REWARD_FUNCTIONS["lin_vel_z"](s, cfg), torch.tensor([0.01, 0.0]))
    torch.testing.assert_close(REWARD_FUNCTIONS["torques"](s, cfg), torch.tensor([48.0, 48.0]))
    torch.testing.assert_close(REWARD_FUNCTIONS["joint_power"](s, cfg), torch.tensor([12.0, 12.0]))
    torch.testing.assert_close(REWARD_FUNCTIONS["action_rate"](s, cfg), torch.tensor([12.0, 12.0]))
    torch.testing.assert_close(REWARD_FUNCTIONS["smoothness"](s, cfg), torch.tensor([12.0, 12.0]))
    leg = torch.zeros(2, 8, 3)
    leg[0, 1, 2] = 5.0
    leg[0, 3, 0] = 0.05  # below the 0.1 N threshold
    torch.testing.assert_close(REWARD_FUNCTIONS["collision"](_state(leg_force=leg), cfg), torch.tensor([1.0, 0.0]))
    feet = torch.zeros(2, 4, 3)
    feet[0, 2] = torch.tensor([5.0, 0.0, 1.0])
    feet[1, 2] = torch.tensor([3.0, 0.0, 1.0])
    torch.testing.assert_close(REWARD_FUNCTIONS["stumble"](_state(foot_force=feet), cfg), torch.tensor([1.0, 0.0]))


def test_reward_table_uses_the_paper_weights_scaled_by_dt():
    cfg = RewardConfig(only_positive=False)
    table = reward_table(cfg)
    assert table["collision"][1] == -10.0 and table["lin_vel_tracking"][1] == 1.5
    # every term but torso clearance, which is not the paper's and is off unless a recipe weights it
    assert set(table) == set(REWARD_FUNCTIONS) - {"torso_clearance"} and table["feet_edge"][1] == -1.0
    s = _state(commands=torch.zeros(2, 3))
    total, terms = compute_rewards(s, cfg, table, dt=0.02)
    torch.testing.assert_close(terms["lin_vel_tracking"], torch.full((2,), 1.5 * 0.02))
    torch.testing.assert_close(total, torch.full((2,), (1.5 + 0.5) * 0.02))


def test_terminations_and_truncations_are_separate(tiny_cfg):
    cfg = dataclasses.replace(tiny_cfg, env=dataclasses.replace(
        tiny_cfg.env, termination=dataclasses.replace(tiny_cfg.env.termination, episode_s=0.1)))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    flags = [env.step(torch.zeros(8, 12)) for _ in range(5)]
    assert not any(r.truncated.any() for r in flags[:4])
    assert flags[4].truncated.all() and not flags[4].terminated.any()
    assert len(flags[4].episode["length"]) == 8 and torch.all(flags[4].episode["length"] == 5)
    assert torch.all(env.episode_length == 0)
    # A robot flipped upside down terminates (roll beyond the limit) and is not a truncation.
    qpos = env.backend.qpos.clone().float()
    qpos[0, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0])
    env.backend.set_state(torch.tensor([0]), qpos[:1], torch.zeros(1, 18))
    r = env.step(torch.zeros(8, 12))
    assert r.terminated[0] and not r.truncated[0]
    env.close()


def _rollout(cfg, seed, steps=30):
    env = LocomotionEnv(cfg, seed=seed)
    env.reset()
    g = torch.Generator().manual_seed(123)
    out = []
    for _ in range(steps):
        r = env.step(0.5 * torch.randn(8, 12, generator=g))
        out.append(r.obs["policy"].clone())
    env.close()
    return torch.stack(out)


def test_same_seed_same_rollout_for_any_thread_count(tiny_cfg):
    a = _rollout(tiny_cfg, seed=3)
    b = _rollout(dataclasses.replace(tiny_cfg, sim=dataclasses.replace(tiny_cfg.sim, nthread=1)), seed=3)
    c = _rollout(tiny_cfg, seed=4)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert (a - c).abs().max() > 1e-3


def test_randomization_sets_per_env_parameters(tiny_cfg):
    env = LocomotionEnv(tiny_cfg, seed=0)
    env.reset()
    p = env.backend.params()
    rc = tiny_cfg.env.randomization
    assert len(set(p["friction"].round(6))) == 8
    assert p["friction"].min() >= rc.friction[0] and p["friction"].max() <= rc.friction[1]
    assert abs(p["added_mass"]).max() <= 3.0 and p["added_mass"].std() > 0
    kp_lo = 20 * rc.kp_factor[0] * rc.motor_strength[0]
    kp_hi = 20 * rc.kp_factor[1] * rc.motor_strength[1]
    assert p["kp"].min() >= kp_lo - 1e-9 and p["kp"].max() <= kp_hi + 1e-9
    m0, m1 = env.backend.models[0], env.backend.models[1]
    assert m0.geom_friction[0, 0] != m1.geom_friction[0, 0]
    assert m0.actuator_gainprm[0, 0] == pytest.approx(p["kp"][0, 0])
    env.close()


def test_actuator_delay_holds_the_previous_targets_for_the_first_physics_steps(tiny_cfg):
    rc = dataclasses.replace(tiny_cfg.env.randomization, action_delay_s=(0.0, 0.015))
    cfg = dataclasses.replace(tiny_cfg, env=dataclasses.replace(tiny_cfg.env, randomization=rc))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    dec = cfg.sim.decimation
    assert env.action_delay.min() >= 0 and env.action_delay.max() <= round(0.015 / cfg.sim.dt)
    assert len(set(env.action_delay.tolist())) > 1  # drawn per env
    previous = 0.4 * torch.ones(8, 12)
    env.step(previous)
    st = env.state_dict()
    new = -0.4 * torch.ones(8, 12)

    def step_with(delay: int, action: torch.Tensor) -> torch.Tensor:
        env.load_state_dict(st)
        env.action_delay[:] = delay
        env.step(action)
        return env.backend.qpos[:, 7:].clone()

    no_delay, partial, whole = step_with(0, new), step_with(2, new), step_with(dec, new)
    # a delay of a whole control step applies only the previous targets
    torch.testing.assert_close(whole, step_with(0, previous), rtol=0, atol=0)
    assert (partial - no_delay).abs().max() > 1e-4 and (partial - whole).abs().max() > 1e-4
    env.load_state_dict(st)
    torch.testing.assert_close(env.action_delay, st["action_delay"])  # resumed exactly
    env.close()


def test_actuator_delay_config_errors(tiny_cfg):
    from sparsewalk.config import ConfigError, RandomizationConfig

    with pytest.raises(ConfigError, match="action_delay_s"):
        RandomizationConfig(action_delay_s=(0.02, 0.01))
    rc = RandomizationConfig(action_delay_s=(0.0, 0.05))
    with pytest.raises(ConfigError, match="below one control period"):
        dataclasses.replace(tiny_cfg, env=dataclasses.replace(tiny_cfg.env, randomization=rc))
