<!--
  Boom and bucket linkage of a 5 t class wheel loader (rated payload about 5.5 t), as MJCF.

  Frame of the model: base_link, the centre of the rear axle, x forward, y left, z up (the frame the
  RTK pose and the LiDAR extrinsics are referenced to). The loader is taken as driving straight, so
  the front frame's articulation is zero and the boom pivot is fixed in base_link.

  Joints are the two angle sensors:
    boom    rotation of the boom about -y at its pivot: 0 with the pivot-to-bucket-pin line
            horizontal, positive raising the bucket.
    bucket  rotation of the bucket about -y at the bucket pin, relative to the boom: 0 with the
            bucket floor parallel to the pivot-to-pin line, positive curling the lip up.
  With both angles zero the bucket floor is horizontal, so the bucket's pitch (positive tilts the
  lip down, the wam convention) is -(boom + bucket).

  Dimensions (m) are the defaults wam.geometry.linkage.LoaderDims reads from this file; a
  log profile's `kinematics:` section overrides them:
    boom_pivot_x_m, boom_pivot_z_m   boom pivot in base_link      (body "boom" pos)
    boom_length_m                    pivot to bucket pin          (body "bucket" pos)
    lip_x_m, lip_z_m                 bucket pin to the cutting-edge midpoint, in the bucket frame
    bucket_width_m                   cutting-edge width           (sites "lip_left"/"lip_right")
-->
<mujoco model="wheel_loader_5t">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="base_link" pos="0 0 0">
      <geom name="chassis" type="box" pos="0.9 0 0.4" size="2.4 1.25 0.6" mass="14000" contype="0" conaffinity="0"/>
      <body name="boom" pos="1.95 0 1.55">
        <joint name="boom" type="hinge" axis="0 -1 0" range="-1.2 0.6"/>
        <geom name="boom_arm" type="capsule" fromto="0 0 0 3.30 0 0" size="0.18" mass="2200" contype="0" conaffinity="0"/>
        <body name="bucket" pos="3.30 0 0">
          <joint name="bucket" type="hinge" axis="0 -1 0" range="-1.2 2.4"/>
          <geom name="bucket_shell" type="box" pos="0.6 0 0.1" size="0.75 1.5 0.55" mass="1800" contype="0" conaffinity="0"/>
          <site name="lip" pos="1.35 0 -0.35" size="0.05"/>
          <site name="lip_left" pos="1.35 1.63 -0.35" size="0.05"/>
          <site name="lip_right" pos="1.35 -1.63 -0.35" size="0.05"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
