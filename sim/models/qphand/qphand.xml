<mujoco model="qphand">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="qphand">
      <joint type="hinge" armature="0.0002" damping="0.01" limited="true"/>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="collision">
        <geom type="capsule" contype="2" conaffinity="0" group="3" density="0" friction="0.5" rgba="0.8 0.3 0.3 0.4"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="palm" childclass="qphand">
      <inertial pos="0 0 0.01" mass="0.3" diaginertia="0.0006 0.0006 0.0011"/>
      <geom class="visual" type="cylinder" size="0.095 0.01" pos="0 0 0.01" rgba="0.3 0.3 0.35 1"/>
      <geom class="collision" type="cylinder" size="0.095 0.01" pos="0 0 0.01"/>
      <body name="f0_base" pos="0.085 0 0" quat="1 0 0 0">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f0_j0" axis="1 0 0" range="-0.7 0.7"/>
        <geom class="visual" type="sphere" size="0.011"/>
        <body name="f0_proximal" pos="0 0 0">
          <joint name="f0_j1" axis="0 1 0" range="-0.6 1.0"/>
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1.281e-05 1.281e-05 1.62e-06"/>
          <geom class="visual" size="0.009" fromto="0 0 0 0 0 -0.06"/>
          <geom class="collision" size="0.0081" fromto="0 0 -0.015 0 0 -0.06"/>
          <body name="f0_anchor" pos="0 0 -0.06">
            <joint name="f0_j2" axis="0 1 0" range="-0.2 2.2"/>
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2.275e-06 2.275e-06 8e-07"/>
            <geom class="visual" size="0.008" fromto="0 0 0 0 0 -0.03"/>
            <geom class="collision" size="0.0072" fromto="0 0 -0.0075 0 0 -0.03"/>
            <site name="f0_anchor_site" pos="0 0 0" size="0.003" group="4"/>
          </body>
        </body>
      </body>
      <body name="f1_base" pos="-0.0425 0.0736122 0" quat="0.5 0 0 0.866025404">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f1_j0" axis="1 0 0" range="-0.7 0.7"/>
        <geom class="visual" type="sphere" size="0.011"/>
        <body name="f1_proximal" pos="0 0 0">
          <joint name="f1_j1" axis="0 1 0" range="-0.6 1.0"/>
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1.281e-05 1.281e-05 1.62e-06"/>
          <geom class="visual" size="0.009" fromto="0 0 0 0 0 -0.06"/>
          <geom class="collision" size="0.0081" fromto="0 0 -0.015 0 0 -0.06"/>
          <body name="f1_anchor" pos="0 0 -0.06">
            <joint name="f1_j2" axis="0 1 0" range="-0.2 2.2"/>
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2.275e-06 2.275e-06 8e-07"/>
            <geom class="visual" size="0.008" fromto="0 0 0 0 0 -0.03"/>
            <geom class="collision" size="0.0072" fromto="0 0 -0.0075 0 0 -0.03"/>
            <site name="f1_anchor_site" pos="0 0 0" size="0.003" group="4"/>
          </body>
        </body>
      </body>
      <body name="f2_base" pos="-0.0425 -0.0736122 0" quat="-0.5 0 0 0.866025404">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="f2_j0" axis="1 0 0" range="-0.7 0.7"/>
        <geom class="visual" type="sphere" size="0.011"/>
        <body name="f2_proximal" pos="0 0 0">
          <joint name="f2_j1" axis="0 1 0" range="-0.6 1.0"/>
          <inertial pos="0 0 -0.03" mass="0.04" diaginertia="1.281e-05 1.281e-05 1.62e-06"/>
          <geom class="visual" size="0.009" fromto="0 0 0 0 0 -0.06"/>
          <geom class="collision" size="0.0081" fromto="0 0 -0.015 0 0 -0.06"/>
          <body name="f2_anchor" pos="0 0 -0.06">
            <joint name="f2_j2" axis="0 1 0" range="-0.2 2.2"/>
            <inertial pos="0 0 -0.015" mass="0.025" diaginertia="2.275e-06 2.275e-06 8e-07"/>
            <geom class="visual" size="0.008" fromto="0 0 0 0 0 -0.03"/>
            <geom class="collision" size="0.0072" fromto="0 0 -0.0075 0 0 -0.03"/>
            <site name="f2_anchor_site" pos="0 0 0" size="0.003" group="4"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
