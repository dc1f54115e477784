data:
  reader: auto
  ontology: null
  keep_padding: false
  level_world: auto
  level_tolerance_deg: 5.0
  ros:
    scan_topic: null
    pose_topic: null
    pose_source: odometry
    tf_parent: odom
    tf_child: base_link
    pose_frame: body
    ros_distro: ros2_humble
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
  bgk_length_scale: 0.6
  bgk_sigma0: 1.0
  bilateral_sigma: 0.15
  min_weight: 0.001
  fill_value: 0.0
  store_float16: false
  compress_maps: false
labels:
  past_frames: 300
  future_frames: 300
patch:
  m: 11
  w: 10
  border_pad: 5
  window_offsets: lattice
  require_observed_centre: true
  elevation_noise: 0.02
  cell_dropout: 0.05
  rotations: true
  flips: true
  dense_stride: 3
model:
  encoder: lw_transformer
  dim: 32
  depth: 8
  heads: 4
  mlp_ratio: 4.0
  dropout: 0.0
  cnn_width: 64
  classifier_hidden: 64
  token_input: true
  relative_heights: true
learning:
  k: 12
  queue: 81920
  m_theta: 0.999
  m_theta_horizon: 0.05
  m_p: 0.99
  m_l: 0.99
  m_l_decay_start: 10
  m_l_end: 0.8
  m_l_power: 2.0
  warmup_epochs: 14
  prototype_seed_epoch: 2
  prototype_seeding: kmeans_tokens
  seed_windows: 512
  assign: balanced
  sinkhorn_eps: 0.05
  tau: 0.07
  lam: 0.5
  loss: sum
  lr: 0.02
  momentum: 0.9
  weight_decay: 1.0e-05
  lr_gamma: 0.95
  epochs: 50
  batch_size: 32
  key_frames: 50
  windows_per_frame: 8
  seed: 0
  workers: 1
  device: auto
  predict_chunk: 128
  predict_compile: false
  predict_class_from: auto
  refit: kmeans
  refit_frames: 16
  refit_iters: 20
  refit_restarts: 5
  min_positives: 20
  positives_check: error
ground_truth:
  past_frames: 20
  future_frames: 20
  stride: 1
  traversable: null
  risky: null
  ignored: null
baselines:
  rule_quantile: 0.95
  rule_risky_factor: 3.0
  ordae_obstacle_height: 0.5
  ordae_epochs: 10
  ordae_lr: 0.001
  ordae_grey:
  - 0.3
  - 0.7
  ordae_heights: relative
  ordae_surface_window: 4.0
  supervised_max_cells: 200000
  supervised_absolute_heights: false
  supervised_net_prior_alpha: 0.0
  rule_risky_factor_choices:
  - 1.5
  - 2.0
  - 3.0
  - 4.0
  - 6.0
  ordae_grey_choices:
  - - 0.3
    - 0.7
  - - 0.2
    - 0.8
  - - 0.1
    - 0.9
  - - 0.4
    - 0.6
  - - 0.5
    - 0.5
  supervised_net_prior_alpha_choices:
  - 0.5
  - 1.0
  supervised_absolute_heights_choices:
  - true
levels:
  mapping: null
  rigid_penetration: 0.16
  driven_quantile: 0.95
  stats_frames: 10
  stages:
  - beyond_drive
  - risky_fallback
  beyond_drive_factor: 2.0
stream:
  rate: 10.0
  dense_stride: 6
  cells: elevation
  threads: 1
  frame_id: world
  global_radius: 500.0
  map_frame: map
  base_frame: base_link
  sensor_frame: lidar
  predictor: auto
  student: null
  student_dtype: auto
distill:
  train_frames: 0:100000:10
  val_frames: 0:100000:30
  width: 32
  first_kernel: 5
  dilations:
  - 2
  - 4
  - 1
  epochs: 30
  batch: 4
  lr: 0.003
  weight_decay: 0.0001
  seed: 0
  threads: 1
