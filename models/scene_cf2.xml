<mujoco model="cf2 scene">
  <!-- A sample scene: `python -m mujoco.viewer --mjcf models/scene_cf2.xml` -->
  <include file="cf2.xml"/>

  <statistic center="0.3 0 0.5" extent="1"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-130" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="0.5 0.5"
      reflectance="0.2"/>
    <material name="pillar" rgba="0.55 0.5 0.45 1"/>
  </asset>

  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" type="directional"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
    <geom name="pillar_a" type="cylinder" size="0.09 0.5" pos="0.45 0.24 0.5" material="pillar"/>
    <geom name="pillar_b" type="cylinder" size="0.09 0.5" pos="0.75 -0.24 0.5" material="pillar"/>
  </worldbody>
</mujoco>
