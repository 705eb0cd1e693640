<!--
  DEEP Robotics Lite3, written for sparsewalk from the maker's published figures
  (Lite3.urdf, MPL-2.0, and the maker's legged_gym config). Primitive shapes only:
  the maker's meshes are not used. Masses, inertias, joint frames, axes and ranges are
  the URDF's; the torso collision box is our own approximation of the torso mesh.
  Joint order (= actuator order): FL, FR, HL, HR x (HipX, HipY, Knee).
-->
<mujoco model="lite3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" iterations="8" ls_iterations="8">
    <flag energy="disable"/>
  </option>

  <default>
    <default class="lite3">
      <!-- robot geoms collide with the world (contype 2 vs conaffinity 2 of the ground) but
           not with each other: (2 & 1) == 0. -->
      <geom contype="2" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"/>
      <joint type="hinge" damping="0.0" armature="0.005" frictionloss="0.0"/>
      <!-- PD in the actuator: tau = kp (q* - q) - kv qdot, clipped to +-30 N m (maker's gains). -->
      <position kp="20" kv="0.7" forcerange="-30 30"/>
      <default class="hipx">
        <joint axis="-1 0 0" range="-0.523 0.523" actuatorfrcrange="-30 30"/>
      </default>
      <default class="hipy">
        <joint axis="0 -1 0" range="-2.67 0.314" actuatorfrcrange="-30 30"/>
      </default>
      <default class="knee">
        <joint axis="0 -1 0" range="0.524 2.792" actuatorfrcrange="-30 30"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="thigh">
        <geom type="box" size="0.01 0.01 0.08" pos="0 0 -0.08" density="0" rgba="0.8 0.45 0.1 1"/>
      </default>
      <default class="shank">
        <geom type="box" size="0.01 0.01 0.09" pos="0 0 -0.09" density="0" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.022" density="0" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="foot_site">
        <site type="sphere" size="0.024" rgba="1 0 0 0.3" group="4"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.36 0.40" rgb2="0.24 0.27 0.30" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2" condim="3" friction="1.0 0.005 0.0001"/>
    <body name="TORSO" pos="0 0 0.3" childclass="lite3">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="5.6056" diaginertia="0.02456 0.05518 0.07016"/>
      <geom name="torso" type="box" size="0.235 0.092 0.055" density="0" rgba="0.85 0.85 0.88 1"/>
      <geom name="head" class="visual" type="box" size="0.02 0.06 0.03" pos="0.25 0 0.0" rgba="0.1 0.1 0.12 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <!-- Head depth-camera mount (RealSense D435i on the real robot). MuJoCo cameras look along -z
           with +y up; the body frame is x forward, so the camera is turned to look along +x and then
           pitched down by 0.5 rad about the body y axis. The depth issue makes pose and pitch config fields. -->
      <site name="head_camera" pos="0.27 0 0.02" size="0.01" group="4"/>
      <camera name="head_depth" pos="0.27 0 0.02" xyaxes="0 -1 0 0.479 0 0.878" fovy="58"/>
      <body name="FL_HIP" pos="0.1745 0.062 0">
        <inertial pos="-0.00601 -0.0066532 0.00034295" mass="0.55" diaginertia="0.0003949 0.0004028 0.0004472"/>
        <joint name="FL_HipX_joint" class="hipx"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071068 0.7071068 0 0" pos="0 0.04868 0"/>
        <body name="FL_THIGH" pos="0 0.09735 0">
          <inertial pos="-0.0052817 -0.014632 -0.042672" mass="0.86" diaginertia="0.005736 0.004960 0.001436"/>
          <joint name="FL_HipY_joint" class="hipy"/>
          <geom name="FL_thigh" class="thigh"/>
          <body name="FL_SHANK" pos="0 0 -0.2">
            <inertial pos="0.0064794 0 -0.12157" mass="0.153" diaginertia="0.00089039 0.00090672 3.1266e-05"/>
            <joint name="FL_Knee_joint" class="knee"/>
            <geom name="FL_shank" class="shank"/>
            <body name="FL_FOOT" pos="0 0 -0.21012">
              <inertial pos="0 0 0" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
              <geom name="FL_foot" class="foot"/>
              <site name="FL_foot_site" class="foot_site"/>
            </body>
          </body>
        </body>
      </body>
      <body name="FR_HIP" pos="0.1745 -0.062 0">
        <inertial pos="-0.010579 0.011358 0.00048546" mass="0.55" diaginertia="0.0004472 0.0004028 0.0003949"/>
        <joint name="FR_HipX_joint" class="hipx"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071068 0.7071068 0 0" pos="0 -0.04868 0"/>
        <body name="FR_THIGH" pos="0 -0.09735 0">
          <inertial pos="-0.0039245 0.025256 -0.025146" mass="0.86" diaginertia="0.005736 0.004960 0.001436"/>
          <joint name="FR_HipY_joint" class="hipy"/>
          <geom name="FR_thigh" class="thigh"/>
          <body name="FR_SHANK" pos="0 0 -0.2">
            <inertial pos="0.0064794 0 -0.12157" mass="0.153" diaginertia="0.00089039 0.00090672 3.1266e-05"/>
            <joint name="FR_Knee_joint" class="knee"/>
            <geom name="FR_shank" class="shank"/>
            <body name="FR_FOOT" pos="0 0 -0.21012">
              <inertial pos="0 0 0" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
              <geom name="FR_foot" class="foot"/>
              <site name="FR_foot_site" class="foot_site"/>
            </body>
          </body>
        </body>
      </body>
      <body name="HL_HIP" pos="-0.1745 0.062 0">
        <inertial pos="0.010905 -0.012636 0.001051" mass="0.55" diaginertia="0.0003949 0.0004028 0.0004472"/>
        <joint name="HL_HipX_joint" class="hipx"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071068 0.7071068 0 0" pos="0 0.04868 0"/>
        <body name="HL_THIGH" pos="0 0.09735 0">
          <inertial pos="-0.0057137 -0.014631 -0.042453" mass="0.86" diaginertia="0.005736 0.004960 0.001436"/>
          <joint name="HL_HipY_joint" class="hipy"/>
          <geom name="HL_thigh" class="thigh"/>
          <body name="HL_SHANK" pos="0 0 -0.2">
            <inertial pos="0.0064794 0 -0.12157" mass="0.153" diaginertia="0.00089039 0.00090672 3.1266e-05"/>
            <joint name="HL_Knee_joint" class="knee"/>
            <geom name="HL_shank" class="shank"/>
            <body name="HL_FOOT" pos="0 0 -0.21012">
              <inertial pos="0 0 0" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
              <geom name="HL_foot" class="foot"/>
              <site name="HL_foot_site" class="foot_site"/>
            </body>
          </body>
        </body>
      </body>
      <body name="HR_HIP" pos="-0.1745 -0.062 0">
        <inertial pos="0.010354 0.011423 0.00049498" mass="0.55" diaginertia="0.0003949 0.0004028 0.0004472"/>
        <joint name="HR_HipX_joint" class="hipx"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071068 0.7071068 0 0" pos="0 -0.04868 0"/>
        <body name="HR_THIGH" pos="0 -0.09735 0">
          <inertial pos="-0.0031903 0.02526 -0.025617" mass="0.86" diaginertia="0.005736 0.004960 0.001436"/>
          <joint name="HR_HipY_joint" class="hipy"/>
          <geom name="HR_thigh" class="thigh"/>
          <body name="HR_SHANK" pos="0 0 -0.2">
            <inertial pos="0.0064794 0 -0.12157" mass="0.153" diaginertia="0.00089039 0.00090672 3.1266e-05"/>
            <joint name="HR_Knee_joint" class="knee"/>
            <geom name="HR_shank" class="shank"/>
            <body name="HR_FOOT" pos="0 0 -0.21012">
              <inertial pos="0 0 0" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
              <geom name="HR_foot" class="foot"/>
              <site name="HR_foot_site" class="foot_site"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FL_HipX" joint="FL_HipX_joint" class="lite3"/>
    <position name="FL_HipY" joint="FL_HipY_joint" class="lite3"/>
    <position name="FL_Knee" joint="FL_Knee_joint" class="lite3"/>
    <position name="FR_HipX" joint="FR_HipX_joint" class="lite3"/>
    <position name="FR_HipY" joint="FR_HipY_joint" class="lite3"/>
    <position name="FR_Knee" joint="FR_Knee_joint" class="lite3"/>
    <position name="HL_HipX" joint="HL_HipX_joint" class="lite3"/>
    <position name="HL_HipY" joint="HL_HipY_joint" class="lite3"/>
    <position name="HL_Knee" joint="HL_Knee_joint" class="lite3"/>
    <position name="HR_HipX" joint="HR_HipX_joint" class="lite3"/>
    <position name="HR_HipY" joint="HR_HipY_joint" class="lite3"/>
    <position name="HR_Knee" joint="HR_Knee_joint" class="lite3"/>
  </actuator>

  <sensor>
    <contact name="FL_foot_contact" geom1="FL_foot" data="force" reduce="netforce" num="1"/>
    <contact name="FR_foot_contact" geom1="FR_foot" data="force" reduce="netforce" num="1"/>
    <contact name="HL_foot_contact" geom1="HL_foot" data="force" reduce="netforce" num="1"/>
    <contact name="HR_foot_contact" geom1="HR_foot" data="force" reduce="netforce" num="1"/>
    <contact name="FL_thigh_contact" geom1="FL_thigh" data="force" reduce="netforce" num="1"/>
    <contact name="FL_shank_contact" geom1="FL_shank" data="force" reduce="netforce" num="1"/>
    <contact name="FR_thigh_contact" geom1="FR_thigh" data="force" reduce="netforce" num="1"/>
    <contact name="FR_shank_contact" geom1="FR_shank" data="force" reduce="netforce" num="1"/>
    <contact name="HL_thigh_contact" geom1="HL_thigh" data="force" reduce="netforce" num="1"/>
    <contact name="HL_shank_contact" geom1="HL_shank" data="force" reduce="netforce" num="1"/>
    <contact name="HR_thigh_contact" geom1="HR_thigh" data="force" reduce="netforce" num="1"/>
    <contact name="HR_shank_contact" geom1="HR_shank" data="force" reduce="netforce" num="1"/>
    <contact name="torso_contact" geom1="torso" data="found" num="1"/>
    <actuatorfrc name="FL_HipX_torque" actuator="FL_HipX"/>
    <actuatorfrc name="FL_HipY_torque" actuator="FL_HipY"/>
    <actuatorfrc name="FL_Knee_torque" actuator="FL_Knee"/>
    <actuatorfrc name="FR_HipX_torque" actuator="FR_HipX"/>
    <actuatorfrc name="FR_HipY_torque" actuator="FR_HipY"/>
    <actuatorfrc name="FR_Knee_torque" actuator="FR_Knee"/>
    <actuatorfrc name="HL_HipX_torque" actuator="HL_HipX"/>
    <actuatorfrc name="HL_HipY_torque" actuator="HL_HipY"/>
    <actuatorfrc name="HL_Knee_torque" actuator="HL_Knee"/>
    <actuatorfrc name="HR_HipX_torque" actuator="HR_HipX"/>
    <actuatorfrc name="HR_HipY_torque" actuator="HR_HipY"/>
    <actuatorfrc name="HR_Knee_torque" actuator="HR_Knee"/>
    <framepos name="FL_foot_pos" objtype="site" objname="FL_foot_site"/>
    <framepos name="FR_foot_pos" objtype="site" objname="FR_foot_site"/>
    <framepos name="HL_foot_pos" objtype="site" objname="HL_foot_site"/>
    <framepos name="HR_foot_pos" objtype="site" objname="HR_foot_site"/>
  </sensor>
</mujoco>
