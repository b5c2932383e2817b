<mujoco model="quadrotor">
  <!--
    dronenav-mj quadrotor: 0.8 kg, X layout, 0.12 m arms (hub to rotor axis).
    Body frame: x forward, y left, z up. Rotors FL (+x+y), FR (+x-y), BR (-x-y), BL (-x+y).
    FL and BR spin clockwise (seen from above), FR and BL counter-clockwise; each motor
    gives thrust along body z and a reaction torque of k = 0.016 N·m per N of thrust.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002"/>

  <default>
    <default class="quadrotor">
      <site group="4" rgba="1 0.5 0 1" size="0.005"/>
      <motor ctrlrange="0 4.5"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
        <default class="prop">
          <geom type="cylinder" size="0.06 0.003" rgba="0.85 0.85 0.9 0.35"/>
        </default>
        <default class="arm">
          <geom type="capsule" size="0.009" rgba="0.15 0.15 0.18 1"/>
        </default>
        <default class="motor_can">
          <geom type="cylinder" size="0.014 0.012" rgba="0.3 0.3 0.32 1"/>
        </default>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" rgba="0.5 0.6 0.7 0.4"/>
        <default class="rotor_collision">
          <geom type="cylinder" size="0.06 0.012"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.12 0.12 0.14 1" specular="0.3" shininess="0.4"/>
    <material name="canopy" rgba="0.85 0.2 0.15 1" specular="0.5" shininess="0.6"/>
  </asset>

  <worldbody>
    <body name="quadrotor" pos="0 0 1" childclass="quadrotor">
      <freejoint name="root"/>
      <!-- 0.5 kg hub and battery, four 0.05 kg motors and 0.025 kg arms at 0.12 m -->
      <inertial pos="0 0 0" mass="0.8" diaginertia="0.0025 0.0025 0.0045"/>
      <geom name="hub_visual" class="visual" type="box" size="0.05 0.04 0.02" material="frame"/>
      <geom name="canopy_visual" class="visual" type="ellipsoid" size="0.045 0.03 0.015"
        pos="0.01 0 0.025" material="canopy"/>
      <geom name="arm_fl_visual" class="arm" fromto="0 0 0 0.0849 0.0849 0"/>
      <geom name="arm_fr_visual" class="arm" fromto="0 0 0 0.0849 -0.0849 0"/>
      <geom name="arm_br_visual" class="arm" fromto="0 0 0 -0.0849 -0.0849 0"/>
      <geom name="arm_bl_visual" class="arm" fromto="0 0 0 -0.0849 0.0849 0"/>
      <geom name="motor_fl_visual" class="motor_can" pos="0.0849 0.0849 0.008"/>
      <geom name="motor_fr_visual" class="motor_can" pos="0.0849 -0.0849 0.008"/>
      <geom name="motor_br_visual" class="motor_can" pos="-0.0849 -0.0849 0.008"/>
      <geom name="motor_bl_visual" class="motor_can" pos="-0.0849 0.0849 0.008"/>
      <geom name="prop_fl_visual" class="prop" pos="0.0849 0.0849 0.023"/>
      <geom name="prop_fr_visual" class="prop" pos="0.0849 -0.0849 0.023" rgba="0.9 0.3 0.2 0.4"/>
      <geom name="prop_br_visual" class="prop" pos="-0.0849 -0.0849 0.023"/>
      <geom name="prop_bl_visual" class="prop" pos="-0.0849 0.0849 0.023" rgba="0.9 0.3 0.2 0.4"/>
      <geom name="frame_collision" class="collision" type="box" size="0.06 0.05 0.03"/>
      <geom name="rotor_fl_collision" class="rotor_collision" pos="0.0849 0.0849 0.015"/>
      <geom name="rotor_fr_collision" class="rotor_collision" pos="0.0849 -0.0849 0.015"/>
      <geom name="rotor_br_collision" class="rotor_collision" pos="-0.0849 -0.0849 0.015"/>
      <geom name="rotor_bl_collision" class="rotor_collision" pos="-0.0849 0.0849 0.015"/>
      <site name="imu" pos="0 0 0"/>
      <site name="rotor_fl" pos="0.0849 0.0849 0.015"/>
      <site name="rotor_fr" pos="0.0849 -0.0849 0.015"/>
      <site name="rotor_br" pos="-0.0849 -0.0849 0.015"/>
      <site name="rotor_bl" pos="-0.0849 0.0849 0.015"/>
    </body>
  </worldbody>

  <actuator>
    <!-- clockwise rotors push the body counter-clockwise (+z torque), and vice versa -->
    <motor name="thrust_fl" class="quadrotor" site="rotor_fl" gear="0 0 1 0 0 0.016"/>
    <motor name="thrust_fr" class="quadrotor" site="rotor_fr" gear="0 0 1 0 0 -0.016"/>
    <motor name="thrust_br" class="quadrotor" site="rotor_br" gear="0 0 1 0 0 0.016"/>
    <motor name="thrust_bl" class="quadrotor" site="rotor_bl" gear="0 0 1 0 0 -0.016"/>
  </actuator>

  <keyframe>
    <!-- 0.8 kg · 9.81 m/s² / 4 = 1.962 N per rotor -->
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="1.962 1.962 1.962 1.962"/>
  </keyframe>
</mujoco>
