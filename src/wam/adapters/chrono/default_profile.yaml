# wam Chrono profile: how to read a folder of Chrono output frames and cut it into scoops.
# Every key is optional in a user profile: what it leaves out comes from this file. Units are SI
# (m, s) unless `units` says the files use another length unit.

particles:
  # Glob of the per-frame particle files (.csv, .h5, .hdf5) in the folder, the tool's files set aside;
  # the frame number is the last run of digits in a name (Chrono's demos write step%06d.csv / .h5).
  pattern: "step*"
  # auto (from the suffix and the header) | gpu-csv | gpu-hdf5 | deme-csv | deme-clump-csv
  format: auto
  # Radius of every sphere [file units]: Chrono::GPU output has no radius column.
  radius: 0.18
  # DEM-Engine clumps: clump_type -> list of [dx, dy, dz, r] sphere offsets in the clump frame.
  clump_templates: {}

tool:
  # mesh: one VTK mesh per frame; pose_log: one ChWriterCSV body pose log.
  source: mesh
  # Glob of the per-frame tool meshes (legacy ASCII VTK, world frame), numbered like the particles.
  mesh_pattern: "step*_mesh.vtk"
  # The tool mesh in its own body frame (a VTK file, relative paths inside the folder), whose
  # points match the per-frame meshes point for point; null: wam's bucket mesh (bucket frame).
  reference_mesh: null
  # ChWriterCSV log of the tool body's pose: t, x, y, z, e0, e1, e2, e3, (file units, seconds).
  pose_log: "tool_pose.csv"
  # Pose of wam's bucket frame (origin at the lip, x forward, z up) in the tool body frame.
  to_bucket:
    xyz: [0.0, 0.0, 0.0]
    rpy_deg: [0.0, 0.0, 0.0]

# Time between two output frames [s] (frame k is at k * frame_dt_s).
frame_dt_s: 0.1
units:
  length: m  # m | cm | mm
# The axis that points up in the files: z (wam's convention) or y (a y-up scene: file x, y, z are
# world x, z, -y, a quarter turn about x).
up_axis: z

# Bulk volume of a load = solid volume of its spheres / packing_fraction (physics.md: 0.55-0.64).
packing_fraction: 0.6
# The domain's changed-region threshold tau_H [m]: half a sphere.
tau_h_m: 0.1
roi: roi10

segmentation:
  # The tool is standing when it moves less than this between frames (the pile settles) [m/s].
  still_speed_mps: 0.02
  # Shortest standing spell that separates two scoops (the settled pre/post frames) [s].
  dwell_s: 0.5
  # A move longer than this between two frames is a relocation (teleport), not tool motion [m].
  max_step_m: 1.0
  # Lip this far under the pre-scoop surface: the cut has begun [m].
  cut_depth_m: 0.05
  # Pitch rate (nose up) above which the bucket curls [deg/s].
  curl_rate_dps: 5.0
  # Least total curl of a scoop [deg].
  min_curl_deg: 10.0
  # Upward lip speed above which the bucket lifts after the curl [m/s].
  lift_speed_mps: 0.05

heightmap:
  resolution_m: 0.2
  # The height maps' world window [x0, y0, x1, y1] in metres; null: the extent of the first frame's
  # particles and of the ground the lip drove over (tool_margin_m around its path), on the 0.2 m cells.
  bounds_m: null
  tool_margin_m: 1.5
  # What a map holds. bank_volume: each sphere's solid volume over packing_fraction, shared among the
  # cells under the plan square of the cube it fills at that packing; the map holds the bulk volume
  # the load is counted in, so a scoop's map drop is its load plus what left the window (the DEM and
  # MPM domains' maps). top: z + r of the highest sphere over each cell, the surface a scanner sees,
  # which also drops where the bucket loosens the bed and rises where it leaves it loose.
  surface: bank_volume
  # A cell no sphere covers is ground (z = 0) inside the window.
  empty_is_ground: true
