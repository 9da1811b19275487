<!-- The Panda at a table: robot (panda.xml) and its world (table.xml), then the task (objects
     added by sim.engines.mujoco from a SceneSpec). World frame: robot base at the origin facing
     +x, table top at z = 0. Camera `front` matches sim.scenes.DEFAULT_CAMERA. -->
<mujoco model="panda_table">
  <include file="panda.xml"/>
  <include file="table.xml"/>
</mujoco>
