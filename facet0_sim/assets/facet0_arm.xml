<!--
  Facet-0 arm: the single source of the robot for MuJoCo and Pinocchio (pin.buildModelFromMJCF).

  A torque-controlled 7-DoF arm with the published Franka Emika Panda kinematics (Franka DH:
  d1=0.333, d3=0.316, a4=0.0825, a5=-0.0825, d5=0.384, a7=0.088, flange d=0.107), Panda joint and
  torque limits, link inertias from the identification of Gaz et al. (RA-L 2019) as used by the
  MuJoCo Menagerie Panda, small joint damping and armature, torque motors. On the flange: the
  wrist F/T sensor (0.02 m thick; site ft_site on the flange face, z out of the flange, x/y of the
  hand), then the hand (rotated -45 deg about the flange axis, as on the Panda) with two coupled
  slide fingers (0..0.04 m each, one position servo, 70 N grip), high-friction fingertip pads, a
  tcp site between the pads (z along the approach direction) and the wrist camera.

  Arm links, hand (with the sensor's tool side) and fingers carry gravcomp="1": the arm
  compensates its own gravity and that of its hand, as a Panda does; a held part is not
  compensated. Gravity compensation acts in joint space, so the F/T sensor still carries the
  tool's weight.

  Collision groups: robot geoms contype=2 conaffinity=1 (touch the environment, not each other);
  environment geoms keep the defaults contype=1 conaffinity=1.
  Mesh-free primitives only. Units: m, kg, rad, N, N*m.
-->
<mujoco model="facet0_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1" limited="true" damping="0.5" armature="0.1"
             actuatorfrcrange="-87 87"/>
      <geom type="capsule" contype="2" conaffinity="1" group="2" rgba="0.95 0.95 0.95 1" density="0"/>
      <default class="wrist">
        <joint damping="0.2" armature="0.05" actuatorfrcrange="-12 12"/>
      </default>
      <default class="dark">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" limited="true" range="0 0.04" damping="2" armature="0.01"
               actuatorfrcrange="-70 70"/>
        <geom type="box" rgba="0.2 0.2 0.22 1" friction="1.0 0.02 0.0002"/>
      </default>
      <default class="pad">
        <geom type="box" condim="4" friction="2.0 0.05 0.0005" rgba="0.85 0.45 0.15 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="arm">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom name="base_geom" type="cylinder" size="0.09 0.05" pos="0 0 0.05" class="dark"/>
      <geom name="base_column" size="0.06 0.09" pos="0 0 0.19"/>

      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom name="link1_geom" size="0.06 0.07" pos="0 0 -0.07"/>

        <body name="link2" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom name="link2_geom" size="0.06 0.1" pos="0 -0.1 0" quat="0.7071068 0.7071068 0 0"/>

          <body name="link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom name="link3_geom" size="0.06 0.06" pos="0 0 -0.08"/>
            <geom name="link3_elbow" size="0.055 0.04" pos="0.0825 0 0"/>

            <body name="link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom name="link4_geom" size="0.055 0.05" pos="-0.0825 0.12 0"
                    quat="0.7071068 0.7071068 0 0"/>

              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" class="wrist" range="-2.8973 2.8973"/>
                <geom name="link5_geom" size="0.05 0.09" pos="0 0.03 -0.15"/>

                <body name="link6" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" class="wrist" range="-0.0175 3.7525"/>
                  <geom name="link6_geom" size="0.045 0.04" pos="0.044 0 0"
                        quat="0.7071068 0 0.7071068 0"/>

                  <body name="link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" class="wrist" range="-2.8973 2.8973"/>
                    <geom name="link7_geom" type="cylinder" size="0.045 0.03" pos="0 0 0.067" class="dark"/>
                    <site name="flange" pos="0 0 0.107" size="0.005" group="4"/>

                    <!-- Hand, mounted on the flange through the wrist F/T sensor. The sensor's tool side
                         belongs to this body, so the force/torque sensors on ft_site (at the flange
                         surface, axes of the hand, z out of the flange) measure everything distal of
                         the flange: sensor tool side, hand, fingers, a held part and contacts.
                         Sites sit directly in this body: Pinocchio 4.1 misplaces sites of a fixed body
                         nested in another fixed body. Inertial: sensor tool side 0.1 kg + Panda hand. -->
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <inertial mass="0.83" pos="-0.00879518 0 0.04518072"
                                fullinertia="0.00118572 0.00269452 0.0017888 0 3.51807e-05 0"/>
                      <site name="ft_site" pos="0 0 0" size="0.006" group="4"/>
                      <geom name="ft_sensor_geom" type="cylinder" size="0.04 0.01" pos="0 0 0.01"
                            rgba="0.55 0.6 0.65 1"/>
                      <geom name="hand_mount" type="cylinder" size="0.035 0.004" pos="0 0 0.024" class="dark"/>
                      <geom name="hand_geom" type="box" size="0.022 0.095 0.03" pos="0 0 0.048"/>
                      <geom name="wrist_camera_housing" type="box" size="0.012 0.015 0.014"
                            pos="0.034 0 0.066" class="dark"/>
                      <site name="tcp" pos="0 0 0.1234" size="0.004" group="4" rgba="1 0 0 1"/>
                      <camera name="wrist" pos="0.047 0 0.075" quat="0.13631295 0.69384348 0.69384348 0.13631295"
                              fovy="75"/>

                      <body name="left_finger" pos="0 0 0.0784" gravcomp="1">
                        <inertial mass="0.015" pos="0 0.008 0.0265" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom name="left_finger_geom" class="finger" size="0.01 0.006 0.0265" pos="0 0.008 0.0265"/>
                        <geom name="left_pad" class="pad" size="0.009 0.001 0.008" pos="0 0.001 0.045"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0784" quat="0 0 0 1" gravcomp="1">
                        <inertial mass="0.015" pos="0 0.008 0.0265" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_joint2" class="finger"/>
                        <geom name="right_finger_geom" class="finger" size="0.01 0.006 0.0265" pos="0 0.008 0.0265"/>
                        <geom name="right_pad" class="pad" size="0.009 0.001 0.008" pos="0 0.001 0.045"/>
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
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <equality>
    <!-- The fingers are coupled (one gripper motor): finger_joint2 = finger_joint1. -->
    <joint name="finger_coupling" joint1="finger_joint2" joint2="finger_joint1" polycoef="0 1 0 0 0"
           solref="0.002 1" solimp="0.99 0.999 0.001"/>
  </equality>

  <tendon>
    <fixed name="split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="joint1_motor" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2_motor" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3_motor" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4_motor" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5_motor" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6_motor" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7_motor" joint="joint7" ctrlrange="-12 12"/>
    <!-- Gripper: one position servo on the mean finger travel (tendon "split", m), its force
         shared equally by the coupled fingers: up to 140 N on the tendon = 70 N grip per finger;
         kv = 2 sqrt(kp m), m = 0.05 kg the fingers' inertia (with armature) in tendon space. -->
    <position name="gripper" tendon="split" kp="8000" kv="40" ctrlrange="0 0.04" forcerange="-140 140"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
  </sensor>
</mujoco>
