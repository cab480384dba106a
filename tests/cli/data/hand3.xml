<!-- A three-finger hand of three hinges per finger, for the command-line tests (fake plant runs only
     need a model file that exists; kinematics tests use the shipped tasks' hand). -->
<mujoco model="cli_test_hand">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="palm">
      <inertial pos="0 0 0" mass="0.3" diaginertia="1e-3 1e-3 1e-3"/>
      <body name="f0_base" pos="0.085 0 0">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f0_j0" type="hinge" axis="1 0 0" range="-0.7 0.7"/>
        <body name="f0_proximal">
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1e-5 1e-5 1e-6"/>
          <joint name="f0_j1" type="hinge" axis="0 1 0" range="-0.6 1.0"/>
          <body name="f0_anchor" pos="0 0 -0.06">
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2e-6 2e-6 8e-7"/>
            <joint name="f0_j2" type="hinge" axis="0 1 0" range="-0.2 2.2"/>
          </body>
        </body>
      </body>
      <body name="f1_base" pos="-0.0425 0.0736122 0" quat="0.5 0 0 0.866025404">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f1_j0" type="hinge" axis="1 0 0" range="-0.7 0.7"/>
        <body name="f1_proximal">
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1e-5 1e-5 1e-6"/>
          <joint name="f1_j1" type="hinge" axis="0 1 0" range="-0.6 1.0"/>
          <body name="f1_anchor" pos="0 0 -0.06">
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2e-6 2e-6 8e-7"/>
            <joint name="f1_j2" type="hinge" axis="0 1 0" range="-0.2 2.2"/>
          </body>
        </body>
      </body>
      <body name="f2_base" pos="-0.0425 -0.0736122 0" quat="-0.5 0 0 0.866025404">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f2_j0" type="hinge" axis="1 0 0" range="-0.7 0.7"/>
        <body name="f2_proximal">
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1e-5 1e-5 1e-6"/>
          <joint name="f2_j1" type="hinge" axis="0 1 0" range="-0.6 1.0"/>
          <body name="f2_anchor" pos="0 0 -0.06">
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2e-6 2e-6 8e-7"/>
            <joint name="f2_j2" type="hinge" axis="0 1 0" range="-0.2 2.2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
