<!--
  jcps arm6: a 6-DOF throwing arm of about 1 m reach (docs/algorithms.md §7.3), written for jcps.
  Shoulder yaw and pitch, elbow pitch, wrist roll, pitch and roll; mounted on a
  pedestal 1 m above the ground, facing +y. The ball (0.1 kg) rides in the hand as
  part of the hand body; its release and flight are computed by jcps.envs.arm.
  Position actuators track the DMP's joint targets; contacts are off (nothing
  touches during a throw), and so is the constraint stage: the actuators' ctrlrange
  keeps every target inside the joint's range, and no joint limit became active in
  900 throws of weights drawn around the initial throw with sigma up to 1000
  (docs/decisions.md). Without constraints MJX's step is a pure rigid-body step, with
  no solver loop.
-->
<mujoco model="arm6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <default>
    <joint type="hinge" damping="0.5" armature="0.02" limited="true"/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.75 0.75 0.8 1"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>
  <worldbody>
    <light pos="0 -1 4" dir="0 0.3 -1"/>
    <geom name="ground" type="plane" size="5 8 0.1" pos="0 3 0" rgba="0.9 0.9 0.85 1"/>
    <geom name="target_area" type="box" size="3 1.5 0.001" pos="0 4.5 0.001" rgba="0.6 0.8 0.6 1"/>
    <geom name="pedestal" type="cylinder" size="0.08 0.5" pos="0 0 0.5" rgba="0.3 0.3 0.35 1"/>
    <body name="base" pos="0 0 1.0">
      <geom name="base" type="cylinder" size="0.1 0.04" mass="4"/>
      <body name="shoulder" pos="0 0 0.08">
        <joint name="shoulder_yaw" axis="0 0 1" range="-2.9 2.9" armature="0.3"/>
        <geom name="shoulder" type="sphere" size="0.07" mass="2.5"/>
        <body name="upper_arm" pos="0 0 0">
          <joint name="shoulder_pitch" axis="1 0 0" range="-2.0 2.0" armature="0.3"/>
          <geom name="upper_arm" fromto="0 0 0 0 0 0.45" size="0.045" mass="2.0"/>
          <body name="forearm" pos="0 0 0.45">
            <joint name="elbow" axis="1 0 0" range="-2.5 2.5" armature="0.15"/>
            <geom name="forearm" fromto="0 0 0 0 0 0.4" size="0.035" mass="1.2"/>
            <body name="wrist" pos="0 0 0.4">
              <joint name="wrist_roll" axis="0 0 1" range="-2.9 2.9" armature="0.01"/>
              <geom name="wrist" type="sphere" size="0.035" mass="0.3"/>
              <body name="wrist2" pos="0 0 0">
                <joint name="wrist_pitch" axis="1 0 0" range="-1.9 1.9" armature="0.01"/>
                <geom name="wrist2" fromto="0 0 0 0 0 0.08" size="0.03" mass="0.25"/>
                <body name="hand" pos="0 0 0.08">
                  <joint name="wrist_yaw" axis="0 0 1" range="-2.9 2.9" armature="0.005"/>
                  <geom name="palm" type="box" size="0.04 0.015 0.04" pos="0 0 0.04" mass="0.3"/>
                  <geom name="ball" type="sphere" size="0.035" pos="0 0.035 0.08" mass="0.1"
                        rgba="0.9 0.3 0.2 1"/>
                  <site name="ball" pos="0 0.035 0.08" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder_yaw" joint="shoulder_yaw" kp="800" dampratio="1"
              ctrlrange="-2.9 2.9" forcerange="-250 250"/>
    <position name="shoulder_pitch" joint="shoulder_pitch" kp="1200" dampratio="1"
              ctrlrange="-2.0 2.0" forcerange="-300 300"/>
    <position name="elbow" joint="elbow" kp="600" dampratio="1"
              ctrlrange="-2.5 2.5" forcerange="-150 150"/>
    <position name="wrist_roll" joint="wrist_roll" kp="20" dampratio="1"
              ctrlrange="-2.9 2.9" forcerange="-20 20"/>
    <position name="wrist_pitch" joint="wrist_pitch" kp="30" dampratio="1"
              ctrlrange="-1.9 1.9" forcerange="-20 20"/>
    <position name="wrist_yaw" joint="wrist_yaw" kp="10" dampratio="1"
              ctrlrange="-2.9 2.9" forcerange="-10 10"/>
  </actuator>
</mujoco>
