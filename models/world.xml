<mujoco model="dronenav world">
  <!-- The look of every dronenav scene, its one source: sim/scene.py starts each map's scene
       from this file and adds what the map decides (light, floor, pillars, goal, cameras, drone);
       scene.xml includes it for a sample scene. -->
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-120" elevation="-35" offwidth="1280" offheight="720"/>
    <quality numstacks="8"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
      width="512" height="3072"/>
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" reflectance="0.2"/>
    <material name="pillar" rgba="0.55 0.5 0.45 1"/>
    <material name="mover" rgba="0.9 0.55 0.12 1"/>
    <material name="goal" rgba="0.2 0.8 0.3 0.5"/>
  </asset>
</mujoco>
