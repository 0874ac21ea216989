<!--
  Scene for the Comau Smart H4 testbed robot: the robot, a floor, lights and a laser tracker on
  its tripod (drawn at the default tracker placement, 4 m in front of the robot; the simulated
  tracker of testbed.tracker may be placed elsewhere). View it with
    python -m mujoco.viewer --mjcf mjcf/comau_smart_h4/scene.xml
-->
<mujoco model="comau_smart_h4 scene">
  <include file="smart_h4.xml"/>

  <statistic center="1.2 0 1.4" extent="4"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
      reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
    <body name="tracker" pos="4 -1 0">
      <geom type="cylinder" size="0.03 0.7" pos="0 0 0.7" rgba="0.2 0.2 0.2 1" contype="0"
        conaffinity="0"/>
      <geom type="box" size="0.12 0.1 0.15" pos="0 0 1.55" rgba="0.85 0.85 0.8 1" contype="0"
        conaffinity="0"/>
      <site name="tracker_site" pos="0 0 1.55" size="0.02"/>
    </body>
  </worldbody>
</mujoco>
