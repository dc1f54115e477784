data:
  reader: auto
  ontology: null
  level_world: auto
  ros:
    scan_topic: null
    pose_topic: null
    pose_source: odometry
    tf_parent: odom
    tf_child: base_link
    pose_frame: body
grid:
  cell_size: 0.2
  size: 40.0
vehicle:
  length: 1.52
  width: 1.38
  wheelbase: 1.1
  track: 1.2
  contacts: null
  lidar_xyz:
  - 0.0
  - 0.0
  - 1.4
  lidar_rpy:
  - 0.0
  - 0.0
  - 0.0
  max_step: 0.25
  max_brush_height: 2.0
  max_slope: 0.35
terrain:
  kind: full
  keep_radius: 60.0
  min_range: 1.0
  max_range: 40.0
  m_bev_scans: 10
  compress_maps: false
labels:
  past_frames: 300
  future_frames: 300
  after_last_scan: true
patch:
  m: 11
  w: 10
  dense_stride: 3
model:
  encoder: lw_transformer
  dim: 32
  depth: 8
  heads: 4
learning:
  k: 12
  queue: 81920
  warmup_epochs: 14
  loss: sum
  lr: 0.02
  epochs: 50
  batch_size: 32
  key_frames: 50
  windows_per_frame: 8
  seed: 0
  workers: 1
  device: auto
  min_positives: 20
ground_truth:
  past_frames: 20
  future_frames: 20
  traversable: null
  risky: null
  ignored: null
baselines:
  rule_risky_factor: 3.0
  ordae_grey:
  - 0.3
  - 0.7
levels:
  mapping: null
  rigid_penetration: 0.16
  driven_quantile: 0.95
  stages:
  - beyond_drive
  - risky_fallback
  beyond_drive_factor: 2.0
  vote: plurality
  steep_compliant: false
stream:
  rate: 10.0
  dense_stride: 6
  cells: elevation
  threads: 1
  map_frame: map
  odom_frame: null
  predictor: auto
  student: null
distill:
  val_frames: 0:100000:30
  with_training: true
learn:
  snapshot_every_s: 30.0
  reservoir: 50
  horizon_s: 300.0
  dense_stride: null
  final_round_s: 60.0
ros2:
  pose_tolerance_s: 0.2
  status_every_s: 5.0
odometry:
  voxel_size: 1.0
  min_range: 1.0
  max_range: 100.0
  deskew: true
  correct_kitti: false
  max_speed: 5.0
  max_accel: 50.0
  threads: 1
  poses: recorded
