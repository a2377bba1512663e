<!-- hook-pull-tab-touch (actor/src/mujoco/pull_tab.rs): one finger with a
     fingernail hooks the pull-tab of a can. Lengths in m, masses in kg.
     The can is fixed (its position is moved per episode); the tab turns
     on a spring hinge at its rivet and rests 0.3 rad up from the lid, so
     that a nail can slide under its rolled end. The finger is a pad capsule
     with a nail plate, a foot under the nail's tip and a lip at the foot's
     end (the nail's tip: the foot and the lip); three slide joints under
     position control move it (gravity compensated). -->
<mujoco model="hook-pull-tab">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".3 .4 .5" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0 -0.3 0.6" dir="0 0.4 -1"/>
    <camera name="side" pos="0.09 -0.12 0.19" xyaxes="0.8 0.6 0 -0.25 0.33 0.91"/>
    <geom name="table" type="box" size="0.3 0.3 0.02" pos="0 0 -0.02" material="grid"/>
    <body name="can" pos="0 0 0.06">
      <geom name="can_wall" type="cylinder" size="0.033 0.06" rgba=".75 .1 .1 1" friction="0.6 0.005 0.0001"/>
      <geom name="lid" type="cylinder" size="0.033 0.001" pos="0 0 0.061" rgba=".8 .8 .82 1"/>
      <body name="tab" pos="0 0.004 0.0625">
        <joint name="tab_hinge" type="hinge" axis="1 0 0" range="-1.3 -0.3" stiffness="0.5" springref="-0.3" damping="0.002" limited="true"/>
        <geom name="tab" type="box" size="0.006 0.0095 0.0006" pos="0 -0.0095 0.0006" rgba=".85 .85 .88 1" mass="0.001" friction="0.8 0.005 0.0001"/>
        <geom name="tab_ring" type="cylinder" size="0.0015 0.006" pos="0 -0.0195 0.0012" euler="0 1.5707963267948966 0" rgba=".85 .85 .88 1" mass="0.0002" friction="0.8 0.005 0.0001"/>
      </body>
    </body>
    <body name="finger" pos="0 -0.031 0.16" gravcomp="1">
      <joint name="finger_x" type="slide" axis="1 0 0" range="-0.04 0.04" damping="20"/>
      <joint name="finger_y" type="slide" axis="0 1 0" range="-0.04 0.04" damping="20"/>
      <joint name="finger_z" type="slide" axis="0 0 1" range="-0.06 0.04" damping="20"/>
      <geom name="finger_pad" type="capsule" fromto="0 0 0.04 0 0 0" size="0.005" rgba=".9 .75 .6 1" mass="0.05"/>
      <geom name="nail" type="box" size="0.004 0.0008 0.006" pos="0 0.0045 -0.010" rgba=".95 .9 .85 1" mass="0.002" friction="0.9 0.005 0.0001"/>
      <geom name="nail_foot" type="box" size="0.004 0.003 0.0005" pos="0 0.0083 -0.0155" rgba=".95 .9 .85 1" mass="0.001" friction="0.9 0.005 0.0001"/>
      <geom name="nail_lip" type="box" size="0.004 0.0005 0.0015" pos="0 0.0108 -0.0135" rgba=".95 .9 .85 1" mass="0.0005" friction="0.9 0.005 0.0001"/>
      <site name="nail_tip" pos="0 0.0083 -0.016" size="0.001"/>
    </body>
  </worldbody>
  <actuator>
    <position name="A_x" joint="finger_x" kp="1000" ctrlrange="-0.04 0.04"/>
    <position name="A_y" joint="finger_y" kp="1000" ctrlrange="-0.04 0.04"/>
    <position name="A_z" joint="finger_z" kp="1000" ctrlrange="-0.06 0.04"/>
  </actuator>
</mujoco>
