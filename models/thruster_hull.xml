<mujoco model="thruster_hull">
  <!-- A neutrally buoyant hull (0.4, 0.2, 0.15) m in water under gravity, centre of mass -->
  <!-- 2 cm below the centre of buoyancy, driven by four thrusters (MuJoCo motors on sites): -->
  <!-- two aft ones push along the hull, two vertical ones fore and aft. The fluid's -->
  <!-- inertia is in MuJoCo's mass matrix, so the thrust accelerates body and fluid together. -->
  <extension>
    <plugin plugin="clebsch.kirchhoff">
      <instance name="fluid">
        <config key="density" value="1000.0"/>
        <config key="buoyancy" value="true"/>
      </instance>
    </plugin>
  </extension>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81" density="0" viscosity="0"/>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <body name="hull" pos="0 0 1" simple="false">
      <freejoint name="hull"/>
      <inertial pos="0 0 -0.02" mass="50.26548245743669" diaginertia="0.6283185307179586 1.8346901096964394 2.0106192982974678"/>
      <geom type="ellipsoid" size="0.4 0.2 0.15" contype="0" conaffinity="0" rgba="0.85 0.55 0.2 1.0"/>
      <site name="aft_port" pos="-0.38 0.1 0" size="0.02"/>
      <site name="aft_starboard" pos="-0.38 -0.1 0" size="0.02"/>
      <site name="fore_vertical" pos="0.25 0 0.05" size="0.02"/>
      <site name="aft_vertical" pos="-0.25 0 0.05" size="0.02"/>
      <plugin instance="fluid"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="aft_port" site="aft_port" gear="1 0 0 0 0 0" ctrlrange="-40 40"/>
    <motor name="aft_starboard" site="aft_starboard" gear="1 0 0 0 0 0" ctrlrange="-40 40"/>
    <motor name="fore_vertical" site="fore_vertical" gear="0 0 1 0 0 0" ctrlrange="-40 40"/>
    <motor name="aft_vertical" site="aft_vertical" gear="0 0 1 0 0 0" ctrlrange="-40 40"/>
  </actuator>
  <keyframe>
    <key name="start" ctrl="10 6 2 -2"/>
  </keyframe>
</mujoco>
