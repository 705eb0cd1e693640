"""The Lite3 MJCF against the maker's figures (reference README and URDF)."""

import copy

import mujoco
import numpy as np
import pytest

from sparsewalk.config import SimConfig
from sparsewalk.robots import lite3
from sparsewalk.sim.mujoco_cpu import load_model


@pytest.fixture(scope="module")
def model():
    return load_model(SimConfig())


def test_model_compiles_with_named_parts(model):
    assert model.nu == 12 and model.njnt == 13  # free joint + 12 hinges
    for name in lite3.JOINT_NAMES:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert j >= 0 and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    for site in lite3.FOOT_SITES + (lite3.CAMERA_SITE,):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    for geom in lite3.FOOT_GEOMS:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert model.geom_size[g, 0] == pytest.approx(0.022)


def test_total_mass_matches_urdf(model):
    total = float(model.body_mass.sum())
    assert abs(total - lite3.TOTAL_MASS_URDF) / lite3.TOTAL_MASS_URDF < 0.01
    assert lite3.TOTAL_MASS_URDF == pytest.approx(11.9376)


def test_joint_ranges_match_reference(model):
    urdf = {"HipX": (-0.523, 0.523), "HipY": (-2.67, 0.314), "Knee": (0.524, 2.792)}
    for name in lite3.JOINT_NAMES:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        kind = name.split("_")[1]
        np.testing.assert_allclose(model.jnt_range[j], urdf[kind], atol=1e-9)


def test_actuators_are_pd_with_maker_gains(model):
    for i, name in enumerate(lite3.ACTUATOR_NAMES):
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) == name
        assert model.actuator_gainprm[i, 0] == pytest.approx(20.0)
        assert model.actuator_biasprm[i, 1] == pytest.approx(-20.0)
        assert model.actuator_biasprm[i, 2] == pytest.approx(-0.7)
        np.testing.assert_allclose(model.actuator_forcerange[i], (-30, 30))


def test_default_pose_kinematic_height(model):
    """Forward kinematics of the default pose puts the foot bottoms 0.276 m below the base."""
    data = mujoco.MjData(model)
    data.qpos[2] = 1.0
    data.qpos[3] = 1.0
    data.qpos[7:] = lite3.DEFAULT_POSE
    mujoco.mj_kinematics(model, data)
    bottoms = [data.site(s).xpos[2] - lite3.FOOT_RADIUS for s in lite3.FOOT_SITES]
    heights = 1.0 - np.array(bottoms)
    np.testing.assert_allclose(heights, lite3.default_base_height(), atol=1e-3)
    assert lite3.default_base_height() == pytest.approx(0.276, abs=1e-3)


def _stand(model, kp: float, seconds: float = 5.0):
    m = copy.copy(model)
    m.actuator_gainprm[:, 0] = kp
    m.actuator_biasprm[:, 1] = -kp
    data = mujoco.MjData(m)
    data.qpos[2] = lite3.default_base_height() + 0.005
    data.qpos[3] = 1.0
    data.qpos[7:] = lite3.DEFAULT_POSE
    data.ctrl[:] = lite3.DEFAULT_POSE
    heights, torso_hits = [], 0
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso")
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, data)
        heights.append(data.qpos[2])
        torso_hits += sum(1 for c in data.contact[: data.ncon] if torso in (c.geom1, c.geom2))
    return np.array(heights), torso_hits, data


def test_stiff_default_pose_pd_stands_at_kinematic_height(model):
    """With a stiff PD on the default pose the base stays within 2 cm of the kinematic 0.276 m for 5 s."""
    heights, torso_hits, _ = _stand(model, kp=200.0)
    assert torso_hits == 0
    assert np.all(np.abs(heights[100:] - lite3.default_base_height()) < 0.02)


def test_maker_gain_pd_holds_the_robot_up(model):
    """The maker's kp = 20 N m/rad is soft for 11.9 kg: the base sags well below 0.276 m (the policy must
    push against it), but the default-pose PD alone still keeps the torso off the ground for 5 s."""
    heights, torso_hits, data = _stand(model, kp=lite3.KP)
    assert torso_hits == 0
    assert heights.min() > 0.15
    assert heights[-1] < lite3.default_base_height() - 0.02  # the sag is real; see the issue note
