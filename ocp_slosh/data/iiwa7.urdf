<?xml version="1.0"?>
<!-- KUKA LBR iiwa 7 R800, kinematics, dynamics and limits (no meshes).
     Datasheet geometry: base-shoulder 0.340 m, shoulder-elbow 0.400 m, elbow-wrist 0.400 m,
     wrist-flange 0.126 m. Axes follow the usual iiwa convention: z, y, z, -y, z, y, z.
     Position limits +-170/120/170/120/170/120/175 deg, velocity limits 98/98/100/130/140/180/180 deg/s.
     Torque limits (effort) 176/176/110/110/110/40/40 Nm (KUKA datasheet).
     Inertial parameters (masses sum to 23.9 kg): the iiwa 7 description of lbr-stack/lbr_fri_ros2_stack
     (lbr_description/urdf/iiwa7/iiwa7_description.xacro), whose link frames sit elsewhere along the
     joint axes: each COM is moved by (source frame origin - this frame origin), both in the base frame
     at q = 0 (all frames of both have identity orientation there); inertias about the COM unchanged.
     See /work/shared/data/iiwa7_dynamics.md and tests/test_dynamics.py. -->
<robot name="iiwa7">
  <link name="iiwa_link_0"><inertial><origin xyz="-0.012857 0 0.069964"/><mass value="4.855658"/><inertia ixx="0.017839" ixy="0" ixz="0.000781" iyy="0.022294" iyz="0" izz="0.021334"/></inertial></link>
  <link name="iiwa_link_1"><inertial><origin xyz="0 -0.034819 0.113299"/><mass value="3.394011"/><inertia ixx="0.021383" ixy="0" ixz="0" iyy="0.020403" iyz="0.003797" izz="0.007563"/></inertial></link>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/><child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728390" upper="2.967059728390" effort="176" velocity="1.710422666954"/>
  </joint>
  <link name="iiwa_link_2"><inertial><origin xyz="0 0.029293 0.086944"/><mass value="4.031991"/><inertia ixx="0.031697" ixy="0" ixz="0" iyy="0.03008" iyz="0.005889" izz="0.009666"/></inertial></link>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/><child link="iiwa_link_2"/>
    <origin xyz="0 0 0.1825" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395102393" upper="2.094395102393" effort="176" velocity="1.710422666954"/>
  </joint>
  <link name="iiwa_link_3"><inertial><origin xyz="0 0.034819 0.126299"/><mass value="3.394011"/><inertia ixx="0.021383" ixy="0" ixz="0" iyy="0.020403" iyz="-0.003797" izz="0.007563"/></inertial></link>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/><child link="iiwa_link_3"/>
    <origin xyz="0 0 0.2045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728390" upper="2.967059728390" effort="110" velocity="1.745329251994"/>
  </joint>
  <link name="iiwa_link_4"><inertial><origin xyz="0 -0.029293 0.086944"/><mass value="4.031989"/><inertia ixx="0.031695" ixy="0" ixz="0" iyy="0.030079" iyz="-0.005889" izz="0.009665"/></inertial></link>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/><child link="iiwa_link_4"/>
    <origin xyz="0 0 0.1955" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.094395102393" upper="2.094395102393" effort="110" velocity="2.268928027593"/>
  </joint>
  <link name="iiwa_link_5"><inertial><origin xyz="0 -0.029824 0.099267"/><mass value="1.529239"/><inertia ixx="0.008485" ixy="0" ixz="0" iyy="0.007136" iyz="0.002806" izz="0.003848"/></inertial></link>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/><child link="iiwa_link_5"/>
    <origin xyz="0 0 0.1845" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728390" upper="2.967059728390" effort="110" velocity="2.443460952792"/>
  </joint>
  <link name="iiwa_link_6"><inertial><origin xyz="0 0.00032 0.00495"/><mass value="2.403626"/><inertia ixx="0.007067" ixy="0" ixz="0" iyy="0.006804" iyz="0.000311" izz="0.004629"/></inertial></link>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/><child link="iiwa_link_6"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395102393" upper="2.094395102393" effort="40" velocity="3.141592653590"/>
  </joint>
  <link name="iiwa_link_7"><inertial><origin xyz="0.000003 -0.000002 0.023782"/><mass value="0.259474"/><inertia ixx="0.000171" ixy="0" ixz="0" iyy="0.000171" iyz="0" izz="0.000299"/></inertial></link>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/><child link="iiwa_link_7"/>
    <origin xyz="0 0 0.081" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326190990" upper="3.054326190990" effort="40" velocity="3.141592653590"/>
  </joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="iiwa_link_7"/><child link="flange"/><origin xyz="0 0 0.0450" rpy="0 0 0"/></joint>
  <!-- container frame: centre of the liquid free surface at rest, 0.10 m along the flange z-axis -->
  <link name="glass"/>
  <joint name="glass_joint" type="fixed"><parent link="flange"/><child link="glass"/><origin xyz="0 0 0.10" rpy="0 0 0"/></joint>
</robot>
