"""Scans per second of the LiDAR simulator, and the time of a whole sequence.

    .venv/bin/python benchmarks/sim_speed.py [--scans 30] [--world meadow] [--sequence 600]

Times ``scan`` (ray casting + sensor model, no disk) over consecutive poses of a route for
64 × 1024 and 64 × 2048, after a warm-up scan (numba compiles or loads its cache). With
``--sequence N`` it also times ``simulate_dataset`` end to end for one N-frame 64 × 1024
sequence (world, route, scans, writing, previews). Target: 600 frames in under 5 minutes.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from terracld.sim.config import SimConfig
from terracld.sim.lidar import beam_directions, build_scene, scan
from terracld.sim.simulate import (
    lidar_extrinsic,
    make_sensor,
    make_world,
    plan_sequences,
    simulate_dataset,
)


def time_scans(config: SimConfig, n: int) -> dict[int, float]:
    world = make_world(config)
    seq = plan_sequences(config.model_copy(update={"sequences": 1, "frames": n + 1}), world)[0]
    scene = build_scene(world.ground, world.objects, config.lidar.extinction["grass"])
    sensor = make_sensor(config.lidar, config.vehicle)
    extrinsic = lidar_extrinsic(config.vehicle)
    out = {}
    for columns in (1024, 2048):
        dirs = beam_directions(
            np.array(config.lidar.elevation_table()),
            columns,
            np.array(config.lidar.azimuth_offsets),
        )
        scan(scene, sensor, dirs, seq.lidar_world[0], extrinsic, 0)  # warm-up
        start = time.perf_counter()
        for i in range(1, n + 1):
            scan(scene, sensor, dirs, seq.lidar_world[i], extrinsic, i)
        out[columns] = n / (time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=30)
    parser.add_argument("--world", default="meadow", choices=["meadow", "gobi"])
    parser.add_argument("--sequence", type=int, default=0, help="frames of a timed full run")
    args = parser.parse_args()
    config = SimConfig(world={"style": args.world})
    print(
        f"cpu cores: {os.cpu_count()}, numba threads: {numba.get_num_threads()}, "
        f"world: {args.world} {config.world.size:.0f} m, {args.scans} scans each"
    )
    for columns, rate in time_scans(config, args.scans).items():
        print(f"  64 x {columns:4d}: {rate:6.1f} scans/s  ({1000 / rate:6.1f} ms a scan)")
    if args.sequence:
        run = config.model_copy(update={"frames": args.sequence, "sequences": 1})
        run.lidar.columns = 1024
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            simulate_dataset(run, Path(tmp), progress=False)
            took = time.perf_counter() - start
        print(
            f"  simulate_dataset, 1 sequence of {args.sequence} frames, 64 x 1024: "
            f"{took:.1f} s ({args.sequence / took:.1f} frames/s; target 600 in < 300 s)"
        )


if __name__ == "__main__":
    main()
