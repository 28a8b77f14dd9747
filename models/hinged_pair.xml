<mujoco model="hinged_pair">
  <!-- A fish-like pair in water, no gravity: a head (0.25, 0.1, 0.08) m on a free joint -->
  <!-- and a tail fin (0.15, 0.02, 0.07) m on a hinge at its rear, both neutrally dense. -->
  <!-- The fluid's inertia of both goes into MuJoCo's mass matrix: body plus fluid keep -->
  <!-- their energy, world impulse and world angular impulse, while each body alone does not. -->
  <extension>
    <plugin plugin="clebsch.kirchhoff">
      <instance name="fluid">
        <config key="density" value="1000.0"/>
      </instance>
    </plugin>
  </extension>
  <option timestep="0.0005" integrator="RK4" gravity="0 0 0" density="0" viscosity="0"/>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <body name="head" pos="0 0 1">
      <freejoint name="head"/>
      <geom type="ellipsoid" size="0.25 0.1 0.08" density="1000" contype="0" conaffinity="0"
            rgba="0.85 0.55 0.2 1.0"/>
      <plugin instance="fluid"/>
      <body name="tail" pos="-0.27 0 0">
        <joint name="tail" type="hinge" axis="0 0 1"/>
        <geom type="ellipsoid" size="0.15 0.02 0.07" pos="-0.15 0 0" density="1000"
              contype="0" conaffinity="0" rgba="0.2 0.5 0.85 1.0"/>
        <plugin instance="fluid"/>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <key name="start" qvel="0.4 0.05 0.0 0.1 0.2 0.6 3.0"/>
  </keyframe>
</mujoco>
