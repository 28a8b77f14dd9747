<mujoco model="heavy_ellipsoid">
  <!-- A neutrally buoyant ellipsoid (0.3, 0.2, 0.1) m in water under gravity, centre of mass -->
  <!-- (0.0, 0.0, -0.02) m from the centre of buoyancy: gravity and buoyancy make a -->
  <!-- righting couple. -->
  <extension>
    <plugin plugin="clebsch.kirchhoff">
      <instance name="fluid">
        <config key="density" value="1000.0"/>
        <config key="buoyancy" value="true"/>
      </instance>
    </plugin>
  </extension>
  <option timestep="0.001" gravity="0.0 0.0 -9.81" density="0" viscosity="0"/>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <body name="ellipsoid" pos="0.0 0.0 1.0" simple="false">
      <freejoint name="ellipsoid"/>
      <inertial pos="0.0 0.0 -0.02" mass="25.13274122871834" diaginertia="0.25132741228718347 0.5026548245743668 0.6534512719466768"/>
      <geom type="ellipsoid" size="0.3 0.2 0.1" contype="0" conaffinity="0" rgba="0.2 0.5 0.85 1.0"/>
      <plugin instance="fluid"/>
    </body>
  </worldbody>
  <keyframe>
    <key name="start" qvel="0.2 0.0 0.1 1.5 -0.5 0.3"/>
  </keyframe>
</mujoco>
