<!-- The world around the robot: table top at z = 0, floor, lights, camera `front` (matches
     sim.scenes.DEFAULT_CAMERA), render settings. Included by scene.xml after the robot; also
     put under the Menagerie Panda by sim.engines.panda.load_menagerie_spec. -->
<mujoco model="table">
  <statistic center="0.45 0 0.2" extent="1.0"/>

  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-25" offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.75 0.8 0.9" rgb2="0.3 0.35 0.4" width="256" height="256"/>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.72 0.6 0.45" rgb2="0.68 0.56 0.42" width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="8 8" reflectance="0.05"/>
    <material name="floor" rgba="0.35 0.35 0.38 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.8 -0.6 1.8" dir="-0.3 0.3 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="1.2 0.8 1.2" dir="-0.5 -0.4 -0.6" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <!-- Table top at z = 0 (table_height 0.0); group 0 = objects and table (ray casts see them). -->
    <geom name="table" type="box" pos="0.4 0 -0.025" size="0.7 0.8 0.025" material="table"
          group="0" contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor"
          group="1" contype="0" conaffinity="0"/>
    <!-- In front of the table looking down obliquely at (0.5, 0, 0): fovy 56 deg (frames the whole workspace), 320 x 240. -->
    <camera name="front" pos="1.35 0 0.45" xyaxes="0 1 0 -0.467888 0 0.883788" fovy="56"/>
  </worldbody>
</mujoco>
