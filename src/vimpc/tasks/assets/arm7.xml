<!--
  arm7: a 7-DOF, Panda-like arm under joint-velocity control, for the reaching task
  arm7_reach (Lambert et al. 2020, fig. 3, app. K). The kinematic chain uses the
  published Denavit-Hartenberg parameters and joint limits of the Franka Emika Panda
  (Franka Control Interface documentation); the capsule shapes, masses, actuators and
  obstacles are this project's own (no mesh or file of another model is used).
  Gravity is off (a gravity-compensated arm); each joint has a velocity servo whose
  command, in rad/s, is the control in [-1, 1]. Only the arm's links and the
  obstacles collide (contype/conaffinity), not the links with one another nor
  with the floor, which is drawn only: the obstacles reach below it, so nothing
  passes under them, and a hand pressed onto a colliding floor would stay there.
  Two physics steps of 33.5 ms make one control period of 0.067 s; the joint
  armature of 1 (reflected rotor inertia) keeps the implicit integrator stable
  at that step (with 0.1 the wrist joints 5 and 7 spin up against their servos).
  Obstacles: a box turned 45 degrees (the wedge) with a corner towards the start,
  and a box beyond its outer corner; the opening between the two (4 cm) is
  narrower than the hand (8 cm).
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0335" gravity="0 0 0" integrator="implicitfast"/>
  <default>
    <joint damping="1" armature="1"/>
    <geom type="capsule" contype="1" conaffinity="0" density="1000" rgba="0.85 0.85 0.9 1"
          solref="0.067 1"/>
    <velocity kv="40" ctrlrange="-1 1" forcerange="-40 40"/>
    <default class="obstacle">
      <geom type="box" contype="0" conaffinity="1" rgba="0.8 0.3 0.3 1"/>
    </default>
  </default>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" contype="0" conaffinity="0"
          rgba="0.9 0.9 0.9 1"/>
    <camera name="front" pos="1.9 0.0 1.3" xyaxes="0 1 0 -0.5 0 0.87"/>
    <camera name="top" pos="0.45 0 2.2" xyaxes="0 -1 0 1 0 0"/>
    <geom name="base" type="cylinder" size="0.08 0.1" pos="0 0 0.1" contype="0"
          conaffinity="0" rgba="0.3 0.3 0.35 1"/>
    <geom name="obstacle_wedge" class="obstacle" pos="0.51 0 0.2" size="0.106 0.106 0.6"
          euler="0 0 0.7854"/>
    <geom name="obstacle_outer" class="obstacle" pos="0.85 0 0.2" size="0.15 0.1 0.6"/>
    <body name="link1" pos="0 0 0.333">
      <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
      <geom fromto="0 0 -0.13 0 0 0" size="0.06" contype="0"/>
      <body name="link2" quat="0.7071068 -0.7071068 0 0">
        <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
        <geom fromto="0 0 0 0 -0.316 0" size="0.06"/>
        <body name="link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0">
          <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
          <geom fromto="0 0 0 0.0825 0 0" size="0.055"/>
          <body name="link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0">
            <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
            <geom fromto="0 0 0 -0.0825 0 0" size="0.055"/>
            <geom fromto="-0.0825 0 0 -0.0825 0.384 0" size="0.05"/>
            <body name="link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0">
              <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
              <geom type="sphere" size="0.05"/>
              <body name="link6" quat="0.7071068 0.7071068 0 0">
                <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                <body name="link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0">
                  <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                  <geom fromto="0 0 0 0 0 0.17" size="0.04" rgba="0.3 0.5 0.9 1"/>
                  <site name="end_effector" pos="0 0 0.2" size="0.02" rgba="0.2 0.2 1 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="joint1" joint="joint1"/>
    <velocity name="joint2" joint="joint2"/>
    <velocity name="joint3" joint="joint3"/>
    <velocity name="joint4" joint="joint4"/>
    <velocity name="joint5" joint="joint5"/>
    <velocity name="joint6" joint="joint6"/>
    <velocity name="joint7" joint="joint7"/>
  </actuator>
</mujoco>
