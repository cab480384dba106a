<!-- A small test hand: a 2-joint wrist (slide + hinge) carrying a palm with three fingers of 3, 3 and 4
     revolute joints. One root body under <worldbody> (Pinocchio's MJCF parser reads only the first). -->
<mujoco model="hand3">
  <compiler angle="radian"/>
  <worldbody>
    <body name="arm_base" pos="0.01 -0.02 0.30" euler="0.1 -0.2 0.3">
      <joint name="wrist_slide" type="slide" axis="0 0 1" range="-0.05 0.05"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="palm" pos="0 0 0.02">
        <joint name="wrist_roll" type="hinge" axis="1 0 0" range="-1 1"/>
        <inertial pos="0 0 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
        <body name="f0_base" pos="0.04 0 0" euler="0 0 0">
          <joint name="f0_j0" type="hinge" axis="0 0 1" range="-1.2 1.2"/>
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <body name="f0_l1" pos="0 0 -0.03" quat="0.9 0.1 0.2 0.1">
            <joint name="f0_j1" type="hinge" axis="0 1 0" pos="0 0 0.005" range="-1.5 1.5"/>
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="f0_anchor" pos="0.005 0 -0.04">
              <joint name="f0_j2" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <site name="f0_tip_site" pos="0 0 -0.02"/>
            </body>
          </body>
        </body>
        <body name="f1_base" pos="-0.02 0.035 0" euler="0 0 2.1">
          <joint name="f1_j0" type="hinge" axis="0 0 1" range="-1.2 1.2"/>
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <body name="f1_l1" pos="0 0 -0.03">
            <joint name="f1_j1" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="f1_anchor" pos="0 0 -0.04">
              <joint name="f1_j2" type="hinge" axis="0.3 1 0" range="-1.5 1.5"/>
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            </body>
          </body>
        </body>
        <body name="f2_base" pos="-0.02 -0.035 0" euler="0 0 -2.1">
          <joint name="f2_j0" type="hinge" axis="0 0 1" range="-1.2 1.2"/>
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <body name="f2_l1" pos="0 0 -0.03">
            <joint name="f2_j1" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="f2_l2" pos="0 0 -0.03">
              <joint name="f2_j2" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <body name="f2_anchor" pos="0 0.003 -0.03">
                <joint name="f2_j3" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
                <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
