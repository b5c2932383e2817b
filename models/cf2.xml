<mujoco model="cf2">
  <!--
    A Crazyflie-2.x-class micro quad, with the published figures that gym-pybullet-drones'
    cf2x.urdf also uses: 0.027 kg, arm 0.0397 m (hub to rotor axis), inertia
    (1.4e-5, 1.4e-5, 2.17e-5) kg·m², thrust-to-weight 2.25, prop radius 0.023 m,
    thrust and drag coefficients kf = 3.16e-10 N/rpm², km = 7.94e-12 N·m/rpm².
    Same actuator semantics as quadrotor.xml: body frame x forward, y left, z up; rotors FL (+x+y),
    FR (+x-y), BR (-x-y), BL (-x+y); FL and BR spin clockwise (seen from above), FR and BL
    counter-clockwise; each motor gives thrust along body z (0 to 2.25·m·g/4 = 0.149 N) and a
    reaction torque of km/kf = 0.0251 N·m per N of thrust.
    Linear body drag (not in this file: the env applies it, off by default), from
    gym-pybullet-drones' drag model at hover (rotor speed sum 4·14,468 rpm = 6,060 rad/s):
    9.1785e-7 · 6,060 = 5.56e-3 N·s/m in x, y and 10.311e-7 · 6,060 = 6.25e-3 N·s/m in z.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002"/>

  <default>
    <default class="cf2">
      <site group="4" rgba="1 0.5 0 1" size="0.002"/>
      <motor ctrlrange="0 0.149"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
        <default class="prop">
          <geom type="cylinder" size="0.023 0.0008" rgba="0.85 0.85 0.9 0.35"/>
        </default>
        <default class="arm">
          <geom type="capsule" size="0.0025" rgba="0.9 0.9 0.9 1"/>
        </default>
        <default class="motor_can">
          <geom type="cylinder" size="0.0035 0.005" rgba="0.2 0.2 0.22 1"/>
        </default>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" rgba="0.5 0.6 0.7 0.4"/>
        <default class="rotor_collision">
          <geom type="cylinder" size="0.023 0.004"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="cf2_board" rgba="0.1 0.35 0.15 1" specular="0.3" shininess="0.4"/>
    <material name="cf2_battery" rgba="0.15 0.15 0.17 1" specular="0.2" shininess="0.3"/>
  </asset>

  <worldbody>
    <body name="cf2" pos="0 0 1" childclass="cf2">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.027" diaginertia="1.4e-5 1.4e-5 2.17e-5"/>
      <geom name="board_visual" class="visual" type="box" size="0.016 0.016 0.0008"
        material="cf2_board"/>
      <geom name="battery_visual" class="visual" type="box" size="0.014 0.009 0.004"
        pos="0 0 0.005" material="cf2_battery"/>
      <geom name="arm_fl_visual" class="arm" fromto="0 0 0 0.02807 0.02807 0"/>
      <geom name="arm_fr_visual" class="arm" fromto="0 0 0 0.02807 -0.02807 0"/>
      <geom name="arm_br_visual" class="arm" fromto="0 0 0 -0.02807 -0.02807 0"/>
      <geom name="arm_bl_visual" class="arm" fromto="0 0 0 -0.02807 0.02807 0"/>
      <geom name="motor_fl_visual" class="motor_can" pos="0.02807 0.02807 0.002"/>
      <geom name="motor_fr_visual" class="motor_can" pos="0.02807 -0.02807 0.002"/>
      <geom name="motor_br_visual" class="motor_can" pos="-0.02807 -0.02807 0.002"/>
      <geom name="motor_bl_visual" class="motor_can" pos="-0.02807 0.02807 0.002"/>
      <geom name="prop_fl_visual" class="prop" pos="0.02807 0.02807 0.008"/>
      <geom name="prop_fr_visual" class="prop" pos="0.02807 -0.02807 0.008" rgba="0.9 0.3 0.2 0.4"/>
      <geom name="prop_br_visual" class="prop" pos="-0.02807 -0.02807 0.008"/>
      <geom name="prop_bl_visual" class="prop" pos="-0.02807 0.02807 0.008" rgba="0.9 0.3 0.2 0.4"/>
      <geom name="frame_collision" class="collision" type="box" size="0.017 0.017 0.006"
        pos="0 0 0.003"/>
      <geom name="rotor_fl_collision" class="rotor_collision" pos="0.02807 0.02807 0.006"/>
      <geom name="rotor_fr_collision" class="rotor_collision" pos="0.02807 -0.02807 0.006"/>
      <geom name="rotor_br_collision" class="rotor_collision" pos="-0.02807 -0.02807 0.006"/>
      <geom name="rotor_bl_collision" class="rotor_collision" pos="-0.02807 0.02807 0.006"/>
      <site name="imu" pos="0 0 0"/>
      <site name="rotor_fl" pos="0.02807 0.02807 0.006"/>
      <site name="rotor_fr" pos="0.02807 -0.02807 0.006"/>
      <site name="rotor_br" pos="-0.02807 -0.02807 0.006"/>
      <site name="rotor_bl" pos="-0.02807 0.02807 0.006"/>
    </body>
  </worldbody>

  <actuator>
    <!-- clockwise rotors push the body counter-clockwise (+z torque), and vice versa -->
    <motor name="thrust_fl" class="cf2" site="rotor_fl" gear="0 0 1 0 0 0.0251"/>
    <motor name="thrust_fr" class="cf2" site="rotor_fr" gear="0 0 1 0 0 -0.0251"/>
    <motor name="thrust_br" class="cf2" site="rotor_br" gear="0 0 1 0 0 0.0251"/>
    <motor name="thrust_bl" class="cf2" site="rotor_bl" gear="0 0 1 0 0 -0.0251"/>
  </actuator>

  <keyframe>
    <!-- 0.027 kg · 9.81 m/s² / 4 = 0.06622 N per rotor -->
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="0.06622 0.06622 0.06622 0.06622"/>
  </keyframe>
</mujoco>
