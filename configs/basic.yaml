# What a user of terracld sets for a new vehicle and a new recording; everything else keeps its
# default (configs/default.yaml lists all settings). Use with `--config configs/basic.yaml`
# after editing the values; how to measure the platform's fields: docs/platform.md.
data:
  reader: auto          # auto, rellis3d, semantickitti or rosbag
vehicle:
  wheelbase: 1.1        # m, front to rear axle
  track: 1.2            # m, left to right wheel contact (centre of the tyres)
  length: 1.52          # m, body footprint along x
  width: 1.38           # m, body footprint along y
  lidar_xyz: [0.0, 0.0, 1.4]    # m, LiDAR origin above the ground point between the axles
  lidar_rpy: [0.0, 0.0, 0.0]    # rad, LiDAR roll, pitch, yaw on the vehicle
  max_step: 0.25        # m, tallest rigid step it climbs
  max_slope: 0.35       # rad, steepest slope it drives
  max_brush_height: 2.0 # m, tallest vegetation it may enter with care
terrain:
  min_range: 1.0        # m, returns nearer the LiDAR (the vehicle itself) are not fused
  max_range: 40.0       # m, returns farther than this are not fused
grid:
  cell_size: 0.2        # m, side of a map cell
  size: 40.0            # m, side of the map around the vehicle
labels:
  past_frames: 300      # scans before t whose wheel tracks are positive cells
  future_frames: 300    # scans after t
learning:
  k: 12                 # learned classes
  epochs: 50
  key_frames: 50        # training frames spread along the drive
  device: auto          # auto (a GPU when there is one), cpu, cuda
levels:
  stages: [beyond_drive, risky_fallback]  # per-cell stages after the class table (docs/levels.md)
stream:
  rate: 10.0            # Hz, the LiDAR's scan rate
