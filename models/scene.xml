<mujoco model="quadrotor scene">
  <!-- A sample scene: `python -m mujoco.viewer --mjcf models/scene.xml` -->
  <include file="world.xml"/>
  <include file="quadrotor.xml"/>

  <statistic center="1 0 1" extent="3"/>

  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" type="directional"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="floor"/>
    <geom name="pillar_a" type="cylinder" size="0.3 1.5" pos="1.5 0.8 1.5" material="pillar"/>
    <geom name="pillar_b" type="cylinder" size="0.3 1.5" pos="2.5 -0.8 1.5" material="pillar"/>
  </worldbody>
</mujoco>
