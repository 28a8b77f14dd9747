<mujoco model="clebsch_ellipsoid">
  <!-- An ellipsoid (0.3, 0.2, 0.1) m of mass 20.1062 kg in water, inertias [0.42687071703162865, 0.2, 0.6]: -->
  <!-- the first one chosen by models.ellipsoid.clebsch_inertia so that body and -->
  <!-- fluid meet Clebsch's condition (a fourth integral exists). -->
  <extension>
    <plugin plugin="clebsch.kirchhoff">
      <instance name="fluid">
        <config key="density" value="1000.0"/>
        <config key="buoyancy" value="false"/>
      </instance>
    </plugin>
  </extension>
  <option timestep="0.001" gravity="0.0 0.0 0.0" density="0" viscosity="0"/>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <body name="ellipsoid" pos="0.0 0.0 1.0" simple="false">
      <freejoint name="ellipsoid"/>
      <inertial pos="0.0 0.0 0.0" mass="20.106192982974676" diaginertia="0.42687071703162865 0.2 0.6"/>
      <geom type="ellipsoid" size="0.3 0.2 0.1" contype="0" conaffinity="0" rgba="0.85 0.55 0.2 1.0"/>
      <plugin instance="fluid"/>
    </body>
  </worldbody>
  <keyframe>
    <key name="start" qvel="0.3 -0.2 0.1 1.0 0.5 -0.8"/>
  </keyframe>
</mujoco>
