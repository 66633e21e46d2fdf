<?xml version="1.0" encoding="utf-8"?>
<!--
  Franka Emika Panda with a two-synergy hand modelled on the qb SoftHand 2 Research.
  Written for xembody (not derived from franka_description's files).

  Kinematics: Franka's published modified (Craig) Denavit-Hartenberg table
  (https://frankaemika.github.io/docs/control_parameters.html):
      joint   a [m]     d [m]   alpha [rad]
        1     0         0.333    0
        2     0         0        -pi/2
        3     0         0.316     pi/2
        4     0.0825    0         pi/2
        5    -0.0825    0.384    -pi/2
        6     0         0         pi/2
        7     0.088     0         pi/2
     flange   0         0.107     0
  Each joint origin is the DH transform RotX(alpha) TransX(a) TransZ(d) written as a URDF
  origin: xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0), axis z. So the frame
  of panda_linkN is DH frame N and the identified inertial parameters apply unchanged.

  Dynamics: masses, centres of mass and inertia tensors (about the centre of mass, in the
  link frame) of links 1-7 from C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano,
  A. De Luca, "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of
  Feasible Parameters Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019.
  panda_link0 is the fixed base (not identified; its mass does not enter the dynamics).

  Limits: Franka datasheet / control parameters page: q_min, q_max [rad], dq_max [rad/s],
  tau_max [Nm] (effort). Joint 4 has q_max = -0.0698, so q = 0 is outside its range.

  Collision shapes: capsules and boxes roughly enclosing each link (no meshes).

  Hand (softhand_palm): the qb SoftHand 2 Research, driven by two synergies (s1 closure in
  [0, 1], s2 manipulation in [-1, 1]; see src/sim/hand.rs). Only the palm is a collider; the
  fingers are represented by a capture region above the palm (src/sim/hand.rs). The hand is
  mounted "at 90 degrees" (paper, platform figure): the fingers continue the flange axis
  (palm x = flange z) and the palm normal is perpendicular to it (palm z = -flange x), like a
  human hand continuing the forearm. In the Panda's natural "wrist bent back" postures
  (q5 = q7 = 0, q6 about 0.5-1.2 rad) the palm then faces up with the fingers pointing back
  towards the base, over x = 0.35-0.45 m, z = 0.1-0.5 m: a posture from which a ball can be
  tossed and caught. (Palm normal = +flange x was tried first: palm-up was then only
  reachable above z = 0.7 m.) The frame of
  softhand_palm sits on the palm surface, z along the palm normal, x towards the fingertips.
  Hand mass 0.5 kg (assumed, the order of qbrobotics' published weight for the SoftHand
  Research) plus a 0.1 kg mounting adapter on the flange (panda_link8).
-->
<robot name="panda_softhand">
  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.041 0 0.05" rpy="0 0 0"/>
      <mass value="2.9"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <collision>
      <origin xyz="-0.045 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.23 0.2 0.14"/></geometry>
    </collision>
  </link>

  <link name="panda_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><capsule radius="0.065" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint1" type="revolute">
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>

  <link name="panda_link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.065" length="0.14"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>

  <link name="panda_link3">
    <inertial>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
    <collision>
      <origin xyz="0.02 0 -0.07" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>

  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>

  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
    <collision>
      <origin xyz="0 0.02 -0.2" rpy="0 0 0"/>
      <geometry><capsule radius="0.055" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>

  <link name="panda_link6">
    <inertial>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/>
    </inertial>
    <collision>
      <origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.05" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>

  <link name="panda_link7">
    <inertial>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><capsule radius="0.045" length="0.05"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>

  <!-- Flange, carrying the hand's mounting adapter (assumed 0.1 kg aluminium plate). -->
  <link name="panda_link8">
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.00005" ixy="0" ixz="0" iyy="0.00005" iyz="0" izz="0.00008"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint8" type="fixed">
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
  </joint>

  <!-- The hand. rpy (0, -pi/2, 0) maps palm x to flange z and palm z to -flange x. -->
  <link name="softhand_palm">
    <inertial>
      <origin xyz="0.01 0 -0.0175" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0013"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0175" rpy="0 0 0"/>
      <geometry><box size="0.1 0.085 0.035"/></geometry>
    </collision>
  </link>
  <joint name="softhand_mount" type="fixed">
    <origin xyz="-0.0175 0 0.08" rpy="0 -1.5707963267948966 0"/>
    <parent link="panda_link8"/>
    <child link="softhand_palm"/>
  </joint>
</robot>
