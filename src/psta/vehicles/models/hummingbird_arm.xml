<!--
  RotorS hummingbird with a 6-DOF serial arm underneath (paper Section V).

  Facts: ../shared/docs/reference-systems.md, section B (RotorS hummingbird,
  ethz-asl/rotors_simulator @ cd813b7).  Units: SI (m, kg, s, rad, N, N m).
  Frames: world z up; body FLU (x forward, y left, z up).

  Base ("base", free joint "base_free"):
    * base link       0.680 kg, inertia diag(0.007, 0.007, 0.012) kg m^2 about
                      its CoM, which is the body origin (the point psta reports:
                      RotorS's base_link / odometry frame);
    * 4 rotors        0.009 kg each at (+0.17, 0, 0.01), (0, +0.17, 0.01),
                      (-0.17, 0, 0.01), (0, -0.17, 0.01) (RotorS order), fixed
                      to the base (no spin DOF, no gyroscopic moment).  Inertia:
                      RotorS's rotor cuboid 0.1 x 0.015 x 0.003 m at its real
                      mass (RotorS multiplies it by its x10 simulation slow-down
                      factor; we do not), averaged over a revolution about z:
                      diag(3.84e-6, 3.84e-6, 7.67e-6) kg m^2;
    * IMU             0.015 kg at the centre, inertia diag(1e-5) kg m^2.
    Base total 0.731 kg; composite inertia about the base origin
    diag(0.007549, 0.007549, 0.013081) kg m^2 (rotor and IMU terms added).

  Rotor actuators "rotor0".."rotor3": ctrl = rotor thrust kf Omega^2, N.  The
  site gear applies ctrl along the rotor's z axis (= body z) and the yaw
  reaction -d_i km ctrl about it, km = 0.016 m, d = (-1, +1, -1, +1) (RotorS:
  cw = -1), so gear z-torque = -d_i km = (+0.016, -0.016, +0.016, -0.016).
  The plant wrapper (psta.vehicles.manipulator) runs the inverse allocation,
  the 838 rad/s limit and RotorS's motor lag, and writes kf Omega^2 here.

  Arm (links arm1..arm6, hinge joints j1..j6, about 0.2 kg, 0.2 m reach from
  the mount at (0, 0, -0.03) under the base; home pose: all joints 0, the arm
  hanging straight down along body -z, its CoM on the body z axis):
    j1  yaw           (body z)        link 0.020 m, 0.030 kg
    j2  shoulder pitch (y)            link 0.080 m, 0.050 kg  (swings the arm
                                      fore and aft: +q2 moves the tip to -x)
    j3  elbow pitch    (y)            link 0.060 m, 0.040 kg
    j4  wrist roll     (link z)       link 0.015 m, 0.025 kg
    j5  wrist pitch    (y)            link 0.015 m, 0.025 kg
    j6  gripper roll   (link z)       link 0.010 m, 0.030 kg
  Links are solid cylinders (radius 10-15 mm) with the matching inertia about
  their own CoM.  Each joint has a servo armature 5e-5 kg m^2 (reflected motor
  inertia of a small geared servo) and a `position` actuator "servo1".."servo6"
  (ctrl = joint set point, rad; kp and dampratio below, torque-limited); the
  servo natural frequencies are about 10-15 Hz at home.

  Numerics: timestep 1 ms (the plant may lower it, manipulator.timestep_s);
  integrator RK4: the base is a smooth free-flying rigid body whose position
  the controllers are asked to hold to millimetres, and RK4 is fourth-order
  accurate there, whereas the implicit integrators are first order in the
  free-body dynamics.  The only stiff parts are the servos; the armature keeps
  their fastest mode at omega h < 0.1, far inside RK4's stability region
  (|omega h| < 2.8), and their damping is modest (dampratio 1).  Contacts are
  disabled: the floor is visual only and the vehicle never touches anything.
  The solver warm start is disabled so that a step is a function of
  (qpos, qvel, ctrl) alone (restorable state, identical reruns).
-->
<mujoco model="hummingbird_arm">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81" density="0" viscosity="0">
    <flag contact="disable" warmstart="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.38 0.42" rgb2="0.55 0.58 0.62"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="12 12" reflectance="0.05"/>
    <material name="frame" rgba="0.15 0.15 0.18 1"/>
    <material name="prop_front" rgba="0.85 0.15 0.15 0.75"/>
    <material name="prop" rgba="0.15 0.35 0.85 0.75"/>
    <material name="link" rgba="0.9 0.6 0.1 1"/>
    <material name="joint" rgba="0.3 0.3 0.3 1"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <joint armature="5e-5" damping="0"/>
    <site group="3" size="0.005"/>
    <default class="rotor">
      <geom type="cylinder" size="0.1 0.0015" material="prop"/>
    </default>
    <default class="arm">
      <geom type="capsule" material="link"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 10" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6"
           castshadow="false"/>
    <!-- visual only (contacts are disabled); the vehicle flies at 1-2 m -->
    <geom name="floor" type="plane" size="8 8 0.1" material="floor" group="0"/>
    <camera name="overview" pos="-4.5 -4.5 3.5" mode="targetbody" target="base"/>

    <body name="base" pos="0 0 1.5">
      <freejoint name="base_free"/>
      <inertial pos="0 0 0" mass="0.68" diaginertia="0.007 0.007 0.012"/>
      <site name="base_origin" pos="0 0 0"/>
      <!-- tracking camera: fixed offset from the vehicle's CoM, fixed world orientation -->
      <camera name="track" mode="trackcom" pos="-0.75 -0.75 0.35" xyaxes="1 -1 0 0.35 0.35 1.5"/>
      <geom name="hull" type="box" size="0.05 0.05 0.02" material="frame"/>
      <geom name="boom_x" type="capsule" fromto="-0.17 0 0.005 0.17 0 0.005" size="0.006"
            material="frame"/>
      <geom name="boom_y" type="capsule" fromto="0 -0.17 0.005 0 0.17 0.005" size="0.006"
            material="frame"/>

      <body name="rotor0" pos="0.17 0 0.01">
        <inertial pos="0 0 0" mass="0.009" diaginertia="3.84e-6 3.84e-6 7.67e-6"/>
        <site name="rotor0" pos="0 0 0"/>
        <geom class="rotor" material="prop_front"/>
      </body>
      <body name="rotor1" pos="0 0.17 0.01">
        <inertial pos="0 0 0" mass="0.009" diaginertia="3.84e-6 3.84e-6 7.67e-6"/>
        <site name="rotor1" pos="0 0 0"/>
        <geom class="rotor"/>
      </body>
      <body name="rotor2" pos="-0.17 0 0.01">
        <inertial pos="0 0 0" mass="0.009" diaginertia="3.84e-6 3.84e-6 7.67e-6"/>
        <site name="rotor2" pos="0 0 0"/>
        <geom class="rotor"/>
      </body>
      <body name="rotor3" pos="0 -0.17 0.01">
        <inertial pos="0 0 0" mass="0.009" diaginertia="3.84e-6 3.84e-6 7.67e-6"/>
        <site name="rotor3" pos="0 0 0"/>
        <geom class="rotor"/>
      </body>
      <body name="imu" pos="0 0 0">
        <inertial pos="0 0 0" mass="0.015" diaginertia="1e-5 1e-5 1e-5"/>
      </body>

      <!-- 6-DOF arm, mounted 0.03 m under the base origin -->
      <body name="arm1" pos="0 0 -0.03">
        <joint name="j1" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
        <inertial pos="0 0 -0.01" mass="0.03" diaginertia="2.69e-6 2.69e-6 3.375e-6"/>
        <site name="arm_mount" pos="0 0 0"/>
        <geom type="cylinder" fromto="0 0 0 0 0 -0.02" size="0.015" material="joint"/>
        <body name="arm2" pos="0 0 -0.02">
          <joint name="j2" type="hinge" axis="0 1 0" range="-1.57 1.57"/>
          <inertial pos="0 0 -0.04" mass="0.05" diaginertia="2.792e-5 2.792e-5 2.5e-6"/>
          <geom class="arm" fromto="0 0 0 0 0 -0.08" size="0.01"/>
          <body name="arm3" pos="0 0 -0.08">
            <joint name="j3" type="hinge" axis="0 1 0" range="-2.0 2.0"/>
            <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1.3e-5 1.3e-5 2e-6"/>
            <geom class="arm" fromto="0 0 0 0 0 -0.06" size="0.009"/>
            <body name="arm4" pos="0 0 -0.06">
              <joint name="j4" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
              <inertial pos="0 0 -0.0075" mass="0.025" diaginertia="1.094e-6 1.094e-6 1.25e-6"/>
              <geom type="cylinder" fromto="0 0 0 0 0 -0.015" size="0.01" material="joint"/>
              <body name="arm5" pos="0 0 -0.015">
                <joint name="j5" type="hinge" axis="0 1 0" range="-1.57 1.57"/>
                <inertial pos="0 0 -0.0075" mass="0.025" diaginertia="1.094e-6 1.094e-6 1.25e-6"/>
                <geom class="arm" fromto="0 0 0 0 0 -0.015" size="0.008"/>
                <body name="arm6" pos="0 0 -0.015">
                  <joint name="j6" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
                  <inertial pos="0 0 -0.005" mass="0.03" diaginertia="1.33e-6 1.33e-6 2.16e-6"/>
                  <geom type="cylinder" fromto="0 0 0 0 0 -0.01" size="0.012" material="joint"/>
                  <geom type="box" pos="0.008 0 -0.018" size="0.002 0.006 0.008" material="frame"/>
                  <geom type="box" pos="-0.008 0 -0.018" size="0.002 0.006 0.008" material="frame"/>
                  <site name="end_effector" pos="0 0 -0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- rotor thrust, N; gear = (force along site z, yaw reaction -d_i km about site z) -->
    <general name="rotor0" site="rotor0" gear="0 0 1 0 0 0.016"/>
    <general name="rotor1" site="rotor1" gear="0 0 1 0 0 -0.016"/>
    <general name="rotor2" site="rotor2" gear="0 0 1 0 0 0.016"/>
    <general name="rotor3" site="rotor3" gear="0 0 1 0 0 -0.016"/>
    <!-- arm servos: ctrl = joint set point, rad -->
    <position name="servo1" joint="j1" kp="0.5" dampratio="1" ctrlrange="-2.9 2.9"
              forcerange="-0.3 0.3"/>
    <position name="servo2" joint="j2" kp="10" dampratio="1" ctrlrange="-1.57 1.57"
              forcerange="-1.5 1.5"/>
    <position name="servo3" joint="j3" kp="3" dampratio="1" ctrlrange="-2.0 2.0"
              forcerange="-1.0 1.0"/>
    <position name="servo4" joint="j4" kp="0.5" dampratio="1" ctrlrange="-2.9 2.9"
              forcerange="-0.3 0.3"/>
    <position name="servo5" joint="j5" kp="0.5" dampratio="1" ctrlrange="-1.57 1.57"
              forcerange="-0.3 0.3"/>
    <position name="servo6" joint="j6" kp="0.3" dampratio="1" ctrlrange="-2.9 2.9"
              forcerange="-0.3 0.3"/>
  </actuator>

  <sensor>
    <!-- interaction between the arm (child arm1) and the base at the mount, site frame -->
    <force name="mount_force" site="arm_mount"/>
    <torque name="mount_torque" site="arm_mount"/>
  </sensor>
</mujoco>
