<!-- Franka Emika Panda: Franka's visual meshes (class visual), primitive collision geometry
     (class collision: capsules/boxes).
     Kinematics: Franka's published DH values as in pybullet_data franka_panda/panda.urdf
     (joint origins, axes, the hand's -45 deg yaw about the flange, finger offsets).
     Joint ranges: Franka's published limits (the URDF's soft safety limits).
     Inertials: Franka's identified dynamic parameters (as used by MuJoCo Menagerie).
     Collision capsules were fitted to pybullet_data's collision meshes (covering: >= 98 %
     of their surface inside, none more than a few mm out).
     Visual meshes: meshes/*.obj, converted from pybullet_data's franka_panda/meshes (Franka
     description, Apache-2.0, meshes/NOTICE) by convert_meshes.py, one per link and colour as in
     MuJoCo Menagerie's Panda; no contacts (contype/conaffinity 0), geom group 2, no mass.
     Names are a shared contract (docs/architecture.md): do not rename. -->
<mujoco model="panda">
  <compiler angle="radian" meshdir="meshes" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <position forcerange="-87 87" kp="4500" kv="450"/>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom contype="1" conaffinity="1" group="3" density="0" friction="1 0.005 0.0001" rgba="0.6 0.6 0.9 0.4"/>
        <default class="fingertip">
          <geom friction="1.5 0.01 0.001" solref="0.004 1" solimp="0.95 0.99 0.001" priority="1" condim="4"/>
        </default>
      </default>
      <default class="wrist">
        <position forcerange="-12 12" kp="2000" kv="200"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" armature="0.1" damping="10"/>
      </default>
    </default>
  </default>

  <asset>
    <!-- Colours of the Franka description's materials -->
    <material name="white" rgba="1 1 1 1"/>
    <material name="off_white" rgba="0.901961 0.921569 0.929412 1"/>
    <material name="dark" rgba="0.25 0.25 0.25 1"/>
    <material name="light_blue" rgba="0.039216 0.541176 0.780392 1"/>
    <material name="red" rgba="1 0 0 1"/>
    <material name="green" rgba="0 1 0 1"/>
    <mesh file="finger_dark.obj"/>
    <mesh file="finger_off_white.obj"/>
    <mesh file="hand_dark.obj"/>
    <mesh file="hand_off_white.obj"/>
    <mesh file="hand_white.obj"/>
    <mesh file="link0_white.obj"/>
    <mesh file="link1_white.obj"/>
    <mesh file="link2_white.obj"/>
    <mesh file="link3_dark.obj"/>
    <mesh file="link3_white.obj"/>
    <mesh file="link4_dark.obj"/>
    <mesh file="link4_white.obj"/>
    <mesh file="link5_dark.obj"/>
    <mesh file="link5_white.obj"/>
    <mesh file="link6_dark.obj"/>
    <mesh file="link6_green.obj"/>
    <mesh file="link6_light_blue.obj"/>
    <mesh file="link6_off_white.obj"/>
    <mesh file="link6_red.obj"/>
    <mesh file="link6_white.obj"/>
    <mesh file="link7_white.obj"/>
  </asset>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974" fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom class="visual" mesh="link0_white" material="white"/>
      <geom class='collision' name='link0_c0' type='box' pos='-0.041 0 0.07' size='0.113 0.095 0.07'/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762" fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1"/>
        <geom class="visual" mesh="link1_white" material="white"/>
        <geom class='collision' name='link1_c0' type='capsule' fromto='0.0002 0 -0.1451 -0.0001 -0.0339 -0.0627' size='0.0719'/>
        <geom class='collision' name='link1_c1' type='capsule' fromto='-0.0024 -0.0779 -0.0089 -0.0017 -0.0228 -0.0039' size='0.0624'/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495" fullinertia="0.0079620 0.028110 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom class="visual" mesh="link2_white" material="white"/>
          <geom class='collision' name='link2_c0' type='capsule' fromto='-0.0011 -0.0406 0.0791 0.0026 -0.0106 0.076' size='0.0646'/>
          <geom class='collision' name='link2_c1' type='capsule' fromto='0.0007 -0.1656 0.0109 0.001 -0.008 0.0332' size='0.07'/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502" fullinertia="0.037242 0.036155 0.010830 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3"/>
            <geom class="visual" mesh="link3_dark" material="dark"/>
            <geom class="visual" mesh="link3_white" material="white"/>
            <geom class='collision' name='link3_c0' type='capsule' fromto='0.0001 0.0005 -0.0786 0.0342 0.0192 -0.0459' size='0.0692'/>
            <geom class='collision' name='link3_c1' type='capsule' fromto='0.079 0.0201 -0.0089 0.0789 0.0569 -0.0095' size='0.0673'/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom class="visual" mesh="link4_dark" material="dark"/>
              <geom class="visual" mesh="link4_white" material="white"/>
              <geom class='collision' name='link4_c0' type='capsule' fromto='-0.0115 0.0426 0.04 -0.0006 -0.0006 0.0421' size='0.0701'/>
              <geom class='collision' name='link4_c1' type='capsule' fromto='-0.0513 0.0365 0.0094 -0.0742 0.0918 0.0029' size='0.0698'/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5"/>
                <geom class="visual" mesh="link5_dark" material="dark"/>
                <geom class="visual" mesh="link5_white" material="white"/>
                <geom class='collision' name='link5_c0' type='capsule' fromto='0.0006 0.0107 -0.2368 -0.0002 0.0641 0.0005' size='0.0672'/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom class="visual" mesh="link6_dark" material="dark"/>
                  <geom class="visual" mesh="link6_green" material="green"/>
                  <geom class="visual" mesh="link6_light_blue" material="light_blue"/>
                  <geom class="visual" mesh="link6_off_white" material="off_white"/>
                  <geom class="visual" mesh="link6_red" material="red"/>
                  <geom class="visual" mesh="link6_white" material="white"/>
                  <geom class='collision' name='link6_c0' type='capsule' fromto='0.0799 -0.0105 -0.0006 0.0121 0.008 0.0067' size='0.0649'/>
                  <geom class='collision' name='link6_c1' type='capsule' fromto='0.0926 0.0468 0.0007 0.08 0.0531 0.0008' size='0.0413'/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7"/>
                    <geom class="visual" mesh="link7_white" material="white"/>
                    <geom class='collision' name='link7_c0' type='capsule' fromto='-0.0054 -0.0055 0.0732 0.0334 0.0328 0.0801' size='0.0486'/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom class="visual" mesh="hand_dark" material="dark"/>
                      <geom class="visual" mesh="hand_off_white" material="off_white"/>
                      <geom class="visual" mesh="hand_white" material="white"/>
                      <geom class='collision' name='hand_c0' type='box' pos='0 0 0.02' size='0.0316 0.102 0.046'/>
                      <site name="gripper" pos="0 0 0.105" size="0.006" rgba="1 0.3 0.1 1" group="4"/>
                      <!-- wrist RGB-D camera (RealSense D405 numbers; boxels/hand_camera.py holds the same mount) -->
                      <camera name="hand" pos="0.05 0 0.04" xyaxes="0 1 0 0.939693 0 -0.342020" fovy="58"/>
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial mass="0.015" pos="0 0.01 0.025" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom class="visual" mesh="finger_dark" material="dark"/>
                        <geom class="visual" mesh="finger_off_white" material="off_white"/>
                        <geom class='fingertip' name='left_finger_pad' type='box' pos='0 0.0105 0.042' size='0.0098 0.0105 0.012'/>
                        <geom class='collision' name='left_finger_base' type='box' pos='0 0.01395 0.015' size='0.0105 0.01245 0.015'/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial mass="0.015" pos="0 -0.01 0.025" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_joint2" class="finger" axis="0 -1 0"/>
                        <geom class="visual" mesh="finger_dark" material="dark" quat="0 0 0 1"/>
                        <geom class="visual" mesh="finger_off_white" material="off_white" quat="0 0 0 1"/>
                        <geom class='fingertip' name='right_finger_pad' type='box' pos='0 -0.0105 0.042' size='0.0098 0.0105 0.012'/>
                        <geom class='collision' name='right_finger_base' type='box' pos='0 -0.01395 0.015' size='0.0105 0.01245 0.015'/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- Pairs that touch through their joint housings in normal motion (beyond parent-child). -->
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link5" body2="link7"/>
    <exclude body1="link6" body2="hand"/>
    <exclude body1="link7" body2="left_finger"/>
    <exclude body1="link7" body2="right_finger"/>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <tendon>
    <!-- Length = finger_joint1 + finger_joint2 = the gripper opening [m]. -->
    <fixed name="split">
      <joint joint="finger_joint1" coef="1"/>
      <joint joint="finger_joint2" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001" solref="0.005 1"/>
  </equality>

  <actuator>
    <position class="panda" name="actuator1" joint="joint1" ctrlrange="-2.8973 2.8973"/>
    <position class="panda" name="actuator2" joint="joint2" ctrlrange="-1.7628 1.7628"/>
    <position class="panda" name="actuator3" joint="joint3" ctrlrange="-2.8973 2.8973" kp="3500" kv="350"/>
    <position class="panda" name="actuator4" joint="joint4" ctrlrange="-3.0718 -0.0698" kp="3500" kv="350"/>
    <position class="wrist" name="actuator5" joint="joint5" ctrlrange="-2.8973 2.8973"/>
    <position class="wrist" name="actuator6" joint="joint6" ctrlrange="-0.0175 3.7525"/>
    <position class="wrist" name="actuator7" joint="joint7" ctrlrange="-2.8973 2.8973"/>
    <!-- Gripper: target opening [m] (0 closed .. 0.08 open); up to 70 N squeeze. -->
    <position class="panda" name="actuator8" tendon="split" ctrlrange="0 0.08" kp="1000" kv="20" forcerange="-70 70"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.785 0 -2.356 0 1.571 0.785 0.04 0.04" ctrl="0 -0.785 0 -2.356 0 1.571 0.785 0.08"/>
  </keyframe>
</mujoco>
