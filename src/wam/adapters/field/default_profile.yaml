# wam log profile: which topic of a loader's ROS2 bag is which, the frames, and the thresholds the
# converter uses. Every key is optional in a user profile: what it leaves out comes from this file.
# Units are SI (m, s, rad); angles in this file are written in degrees where the key says `_deg`.

# The frame every sensor is referenced to: the centre of the rear axle (x forward, y left, z up).
base_frame: base_link

topics:
  # sensor_msgs/msg/PointCloud2, one per LiDAR; `frame` is the cloud's header.frame_id. A spinning
  # LiDAR whose clouds carry per-point time is de-skewed with `time_field` (its name, e.g. Ouster `t`,
  # Velodyne `time`: time since the header stamp) and `time_unit` (s, ms, us or ns; default s):
  #   - {topic: /os/points, frame: os_sensor, time_field: t, time_unit: ns}
  lidars:
    - {topic: /lidar/front/points, frame: lidar_front}
    - {topic: /lidar/left/points, frame: lidar_left}
    - {topic: /lidar/right/points, frame: lidar_right}
  # nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped: the RTK pose of base_frame in the world.
  pose: /rtk/odom
  # sensor_msgs/msg/JointState holding the boom and bucket angle sensors (radians).
  joints: /loader/joint_states
  boom_joint: boom
  bucket_joint: bucket
  # std_msgs/msg/Float64 or Float32 (m^3), one per scoop, stamped by the bag's receive time;
  # set to null and give `labels_csv` to read a sidecar CSV instead.
  volume: /loader/scoop_volume
  # tf2_msgs/msg/TFMessage with base_frame -> LiDAR frames; ignored when `calibration` is given.
  tf_static: /tf_static

# Sidecar CSV of labels (columns time_s, volume_m3; time_s in the bag's clock, seconds). A relative
# path is taken next to the bag. Used when topics.volume is null or absent from the bag.
labels_csv: null
# Calibration YAML of extrinsics ({frames: {lidar_front: {xyz: [..], rpy_deg: [..]}}}); a relative
# path is taken next to the bag. null: read /tf_static.
calibration: null

# Frames a pose topic may be of other than base_frame (Odometry child_frame_id, e.g. a GNSS
# antenna), each with its lever arm: the frame's origin in base_frame [m], axes parallel to it.
# A pose of a frame that is neither base_frame nor listed here is an error. PoseStamped has no
# child frame: it is taken as base_frame.
pose_frames: {}

# Bucket (wam.geometry.bucket.Bucket fields; empty: the 6 m^3 default). Sets the cutting-edge
# keypoints, the footprint of the sweep and the capacity C of the store.
bucket: {}

# Loader linkage (see wam/geometry/loader.xml); any key here overrides the MJCF default.
kinematics: {}

segmentation:
  boom_low_deg: -20.0        # boom below this angle: bucket near the ground (dig posture)
  move_speed_mps: 0.15       # |speed| above this: the vehicle is moving
  speed_window_s: 0.5        # speed is a centred difference of RTK positions over this window
  dwell_s: 0.6               # the vehicle stands still at least this long before and after a scoop
  min_curl_deg: 20.0         # the bucket turns lip-up relative to the boom at least this much in a scoop
  min_retreat_m: 2.0         # the loader backs off at least this far after a scoop
  min_approach_m: 0.5        # forward travel with the boom low that makes a stretch a scoop candidate (less: a creep into a dwell)
  min_lift_deg: 10.0         # boom rises at least this much after the curl
  curl_rate_dps: 8.0         # bucket rate relative to the boom above which a frame is in the curl phase
  lift_rate_dps: 4.0         # boom rate above which a frame is in the lift phase
  max_pose_gap_s: 0.5        # a longer gap between poses inside an event is a pose gap
  label_window_s: 15.0       # a label belongs to the event whose post-scoop dwell precedes it by at most this

heightmap:
  resolution_m: 0.2          # grid_map convention: cells aligned to multiples of the resolution
  pre_window_s: 4.0          # pre-scoop keyframes: scans up to this long before the pre-scoop dwell ends
  min_points: 3              # a cell with fewer points is invalid (NaN), never zero
  extent_m: 24.0             # side of the square world window rasterised around each scoop
  max_range_m: 40.0          # LiDAR points farther than this from their sensor are dropped
  self_filter_margin_m: 0.3  # points within the bucket's box grown by this are the loader itself
  icp_max_distance_m: 0.5    # ICP correspondence distance for the post-scoop alignment
  icp_exclude_m: 1.0         # cells within this of the swept area are left out of the ICP fit
  calibration_tolerance_m: 0.15  # LiDARs whose clouds disagree by more than this do not fit

# Changed-region threshold tau_H of the store [m]: above the LiDAR map's noise floor.
tau_h_m: 0.05

roi: roi10                  # RoiSpec name of the samples (wam.geometry.roi: roi5, roi10, global60)
