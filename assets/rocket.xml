<!--
  pdgsim truth-plant vehicle: one rigid body on a free joint, a gimballed main engine, a
  three-axis RCS, four compliant landing legs and a ground plane.

  This file is the asset only (dm_control style). pdgsim/plants/mujoco_plant.py loads it with
  MjSpec and writes every number that depends on the scenario before compiling: vehicle mass,
  inertia and inertial offset, engine pivot and centre-of-pressure sites, foot positions (so the
  feet touch the ground when the CoM is at plant.touchdown_height), leg stiffness / damping /
  stroke, foot mass, ground friction, timestep and gravity. The numbers written here are
  placeholders of the right magnitude for the thesis vehicle (Tables 4.1 / 4.2).

  Conventions: the vehicle body frame is the thesis body frame B (z along the long axis, up when
  upright) and its origin is the centre of mass of the whole vehicle (body + feet) with the legs
  unloaded. MuJoCo's own fluid model stays off (density = viscosity = 0): drag, eq. (3.7), is
  applied by the wrapper through xfrc_applied.
-->
<mujoco model="pdgsim_rocket">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.002" integrator="RK4" gravity="0 0 -9.81" density="0" viscosity="0"/>
  <size memory="1M"/>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <map znear="0.1" zfar="5000"/>
  </visual>

  <default>
    <!-- collision classes: only the ground (contype 1) collides with vehicle geoms (contype 2) -->
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="collide">
      <geom contype="2" conaffinity="1" group="0" friction="0.8 0.005 0.0001"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 500" dir="0 0.3 -1"/>
    <geom name="ground" type="plane" size="2000 2000 1" contype="1" conaffinity="2"
          friction="0.8 0.005 0.0001" rgba="0.45 0.42 0.38 1"/>

    <!-- simple="false": the mass and inertia are rewritten at run time (propellant depletion) -->
    <body name="vehicle" pos="0 0 300" simple="false">
      <freejoint name="root" align="false"/>
      <!-- ipos / mass / diaginertia are overwritten by the wrapper (see module docstring) -->
      <inertial pos="0 0 0.1" mass="44000" diaginertia="3.5e6 3.5e6 4.0e4"/>

      <!-- airframe: collides with the ground only if the vehicle falls over -->
      <geom name="airframe" class="collide" type="capsule" fromto="0 0 -16 0 0 20" size="1.83"
            rgba="0.92 0.92 0.95 1"/>
      <geom name="engine_bell" class="visual" type="cylinder" pos="0 0 -3" size="1.2 0.8"
            rgba="0.2 0.2 0.22 1"/>

      <site name="com" pos="0 0 0" size="0.3" rgba="1 1 0 1"/>
      <site name="engine_pivot" pos="0 0 -3" size="0.4" rgba="1 0.4 0 1"/>
      <site name="cp" pos="0 0 1.5" size="0.3" rgba="0 0.6 1 1"/>

      <!-- landing legs: rigid struts on the airframe, a sprung foot on a slide joint along z_B
           (shock absorber: stiffness, damping, hard stop at the stroke). The joint armature is
           the reflected inertia of the absorber's moving parts: with the light foot it is the
           inertia the damper acts on, so RK4 stays stable (damping * timestep / (foot mass +
           armature) below about 1) without adding mass to the vehicle. -->
      <geom name="strut_px" class="visual" type="capsule" fromto="1.8 0 -12 9 0 -19.5" size="0.2"/>
      <geom name="strut_nx" class="visual" type="capsule" fromto="-1.8 0 -12 -9 0 -19.5" size="0.2"/>
      <geom name="strut_py" class="visual" type="capsule" fromto="0 1.8 -12 0 9 -19.5" size="0.2"/>
      <geom name="strut_ny" class="visual" type="capsule" fromto="0 -1.8 -12 0 -9 -19.5" size="0.2"/>

      <body name="foot_px" pos="9 0 -19.5">
        <joint name="leg_px" type="slide" axis="0 0 1" range="-0.2 1.0" stiffness="1e6"
               damping="2.5e5" armature="650"/>
        <inertial pos="0 0 0" mass="20" diaginertia="2 2 2"/>
        <geom name="foot_px" class="collide" type="sphere" size="0.5" rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="foot_nx" pos="-9 0 -19.5">
        <joint name="leg_nx" type="slide" axis="0 0 1" range="-0.2 1.0" stiffness="1e6"
               damping="2.5e5" armature="650"/>
        <inertial pos="0 0 0" mass="20" diaginertia="2 2 2"/>
        <geom name="foot_nx" class="collide" type="sphere" size="0.5" rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="foot_py" pos="0 9 -19.5">
        <joint name="leg_py" type="slide" axis="0 0 1" range="-0.2 1.0" stiffness="1e6"
               damping="2.5e5" armature="650"/>
        <inertial pos="0 0 0" mass="20" diaginertia="2 2 2"/>
        <geom name="foot_py" class="collide" type="sphere" size="0.5" rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="foot_ny" pos="0 -9 -19.5">
        <joint name="leg_ny" type="slide" axis="0 0 1" range="-0.2 1.0" stiffness="1e6"
               damping="2.5e5" armature="650"/>
        <inertial pos="0 0 0" mass="20" diaginertia="2 2 2"/>
        <geom name="foot_ny" class="collide" type="sphere" size="0.5" rgba="0.3 0.3 0.3 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- main engine: force along the gimballed thrust direction at the pivot; the wrapper writes
         the direction (body frame) into the first three gear entries and |F| into ctrl -->
    <motor name="engine" site="engine_pivot" gear="0 0 1 0 0 0"/>
    <!-- RCS: pure torques about the body axes (ctrl = tau_B component, N m) -->
    <motor name="rcs_x" site="com" gear="0 0 0 1 0 0"/>
    <motor name="rcs_y" site="com" gear="0 0 0 0 1 0"/>
    <motor name="rcs_z" site="com" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
