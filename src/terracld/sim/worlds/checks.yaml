# Eight further simulated worlds on other terrain, sensors and vehicles than the benchmark's
# three, to try each design choice on ground it was not made on (docs/experiments.md).
# `terracld benchmark --worlds checks` simulates and runs them. Each entry:
#   style, seed, frames   the simulated world's style, its seed, scans a route (three routes)
#   val_frames, test_frames   the frames scored on the validation and the test route
#   sim                   simulator sections over the style's defaults (SimConfig: world,
#                         lidar, route, vehicle); the vehicle is the platform terracld is told of
#   ground_truth          where the world's class table differs from its style's (sim/worlds/)
#   tries                 what the world tries
bushy:
  tries: a meadow with dense low bushes and rocks
  style: meadow
  seed: 7
  frames: 200
  val_frames: "0:100000:10"
  test_frames: "0:100000:5"
  sim:
    world: {densities: {low_bush: 200.0, tall_bush: 80.0, rock: 40.0}}
check2:
  tries: the hills with more rocks, trees and bushes, a 32-beam LiDAR, a 2.2 m vehicle
  style: hills
  seed: 11
  frames: 200
  val_frames: "0:200:10"
  test_frames: "0:200:5"
  sim:
    world: {densities: {rock: 40.0, tree: 40.0, low_bush: 100.0}}
    lidar: {beams: 32, elevation_max: 22.5, elevation_min: -22.5, azimuth_offsets: [0.0],
            max_range: 100.0}
    vehicle: {length: 2.2, width: 1.6, wheelbase: 1.6, track: 1.3, lidar_xyz: [0.0, 0.0, 1.9],
              max_step: 0.30, max_slope: 0.30}
check3:
  tries: a small UGV (1.0 x 0.8 m) on a meadow of stronger relief, more bushes
  style: meadow
  seed: 23
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    world: {relief: 1.2, relief_wavelength: 25.0,
            densities: {low_bush: 120.0, tall_bush: 60.0, tree: 30.0, rock: 20.0, log: 4.0}}
    lidar: {beams: 64, elevation_max: 22.5, elevation_min: -22.5, azimuth_offsets: [0.0]}
    route: {speed: 1.5}
    vehicle: {length: 1.0, width: 0.8, wheelbase: 0.7, track: 0.7, lidar_xyz: [0.0, 0.0, 0.9],
              max_step: 0.15, max_slope: 0.40}
check4:
  tries: the small UGV of check3 on the gobi
  style: gobi
  seed: 29
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    lidar: {beams: 64, elevation_max: 22.5, elevation_min: -22.5, azimuth_offsets: [0.0]}
    route: {speed: 1.5}
    vehicle: {length: 1.0, width: 0.8, wheelbase: 0.7, track: 0.7, lidar_xyz: [0.0, 0.0, 0.9],
              max_step: 0.15, max_slope: 0.40}
check5:
  tries: a 16-beam LiDAR on a gobi with more rocks and low bushes, driven at 3 m/s
  style: gobi
  seed: 31
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    world: {densities: {rock: 30.0, low_bush: 40.0}}
    lidar: {beams: 16, columns: 1024, elevation_max: 15.0, elevation_min: -15.0,
            azimuth_offsets: [0.0], max_range: 100.0}
    route: {speed: 3.0}
    vehicle: {length: 1.8, width: 1.2, wheelbase: 1.3, track: 1.0, lidar_xyz: [0.0, 0.0, 1.0],
              max_step: 0.20}
check6:
  tries: the hills on steep relief (std 2.5 m over 30 m)
  style: hills
  seed: 37
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    world: {relief: 2.5, relief_wavelength: 30.0}
check7:
  tries: dense bushes and rocks, a 32-beam LiDAR looking down, a 3.0 x 2.0 m vehicle
  style: meadow
  seed: 43
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    world: {densities: {tall_bush: 120.0, low_bush: 150.0, rock: 25.0}}
    lidar: {beams: 32, columns: 1024, elevation_max: 10.0, elevation_min: -30.0,
            azimuth_offsets: [0.0], max_range: 100.0, body_height: 1.8}
    vehicle: {length: 3.0, width: 2.0, wheelbase: 2.2, track: 1.7, lidar_xyz: [0.0, 0.0, 2.0],
              max_step: 0.30, max_slope: 0.30}
check8:
  tries: a steeper meadow, a 40-beam LiDAR, a vehicle that drives bare earth
  style: meadow
  seed: 47
  frames: 300
  val_frames: "0:300:15"
  test_frames: "0:300:6"
  sim:
    world: {relief: 1.0, relief_wavelength: 30.0,
            densities: {tall_bush: 70.0, low_bush: 90.0, log: 6.0, rock: 8.0, tree: 30.0}}
    lidar: {beams: 40, columns: 2048, elevation_max: 7.0, elevation_min: -16.0,
            azimuth_offsets: [0.0], max_range: 120.0, body_height: 1.4}
    vehicle: {length: 2.4, width: 1.8, wheelbase: 1.8, track: 1.5, lidar_xyz: [0.0, 0.0, 1.6],
              max_step: 0.25, max_slope: 0.40}
  ground_truth:
    traversable: [grass, puddle, asphalt, concrete, dirt, mud]
