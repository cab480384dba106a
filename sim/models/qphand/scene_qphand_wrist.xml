<mujoco model="qphand_wrist scene">
  <include file="qphand_wrist.xml"/>
  <statistic center="0 0 -0.05" extent="0.25"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25"/>
  </visual>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1" directional="true"/>
  </worldbody>
</mujoco>
