"""The figures docs/real-data.md and docs/platform.md give for the ten real KITTI scans.

    .venv/bin/python benchmarks/real_kitti_figures.py [--data ../shared/data/kitti-odometry-00]

Prints, with ``configs/kitti.yaml``: the route of the LiDAR poses; the median √Σ̂ of the
road-like cells of F_t after the ten scans for the reader's pose chain and for the mistakes a
reader can make with ``Tr`` (dropped, inverted, 3° off in pitch, the LiDAR in the camera's world
frame unlevelled and levelled); the observed height under the car at each scan, with the KITTI
car's and the Warthog's mounting; the drive's tilt; the positive cells of the drive and how
many of them the scans observe, beside those beyond the car's own blind zone. The helpers are
the ones ``tests/test_real_kitti.py`` checks these figures with.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from terracld.config import load_config  # noqa: E402
from terracld.data.factory import open_from_config  # noqa: E402
from terracld.data.level import drive_up, level_poses, tilt_of  # noqa: E402
from terracld.data.poses import route_length  # noqa: E402
from terracld.labels.frames import label_frames, label_kwargs  # noqa: E402
from test_real_kitti import (  # noqa: E402
    KITTI,
    KITTI_PRESET,
    _rot_y,
    beyond_blind_zones,
    blind_zone,
    camera_poses_and_tr,
    footprint_cells,
    fused_maps,
    road_sharpness,
)


def heights_under(cfg, scans, poses) -> list[str]:
    """The median observed height under the body at each scan (``-`` under 20 cells)."""
    t_bl = cfg.vehicle.body_to_lidar()
    v = cfg.vehicle
    out = []
    for fmap, pose in zip(fused_maps(cfg, scans, poses), poses, strict=True):
        under = footprint_cells(fmap, pose @ np.linalg.inv(t_bl), v.length, v.width)
        under &= fmap.channel("observed") > 0
        out.append(f"{np.median(fmap.channel('mu_obs')[under]):+.3f}" if under.sum() >= 20 else "-")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=KITTI, help="the KITTI folder")
    args = parser.parse_args()
    cfg = load_config(KITTI_PRESET)
    seq = open_from_config(args.data, cfg.data, None, cfg.vehicle.body_to_lidar()).sequence("00")
    scans = [seq.frame(i).points for i in seq.indices]
    print(f"route of the LiDAR poses: {route_length(seq.poses):.2f} m over {len(scans)} scans")
    up = drive_up(seq.poses, cfg.vehicle.body_to_lidar())
    print(f"drive's tilt: {math.degrees(tilt_of(up)):.2f}°")

    cam, tr = camera_poses_and_tr(args.data)
    wrong = tr @ _rot_y(math.radians(3.0))
    in_cam_world = cam @ tr
    levelled, tilt, _ = level_poses(in_cam_world, cfg.vehicle.body_to_lidar(), "always")
    chains = {
        "Tr⁻¹ · T_cam · Tr (the reader)": seq.poses,
        "T_cam (Tr dropped)": cam,
        "Tr · T_cam · Tr⁻¹ (Tr inverted)": tr @ cam @ np.linalg.inv(tr),
        "Tr off by 3° in pitch": np.linalg.inv(wrong) @ cam @ wrong,
        f"T_cam · Tr unlevelled (tilted {math.degrees(tilt):.1f}°)": in_cam_world,
        "T_cam · Tr levelled": levelled,
    }
    print("\nmedian √Σ̂ of the road-like cells after scan 9:")
    for name, poses in chains.items():
        value, cells = road_sharpness(fused_maps(cfg, scans, poses)[-1])
        print(f"  {name:45s} {value:.3f} m over {cells} cells")

    print("\nmedian observed height under the car, scans 0-9 (m):")
    print("  KITTI car:", " ".join(heights_under(cfg, scans, seq.poses)))
    warthog = load_config(REPO / "configs" / "warthog.yaml")
    print("  Warthog's mounting:", " ".join(heights_under(warthog, scans, seq.poses)))

    fmap = fused_maps(cfg, scans, seq.poses)[-1]
    (lf,) = label_frames(seq, [9], **label_kwargs(cfg), with_height=False)
    positive, observed = lf.positive, fmap.channel("observed") > 0
    zones = [blind_zone(p, cfg.vehicle.track / 2, cfg.terrain.min_range) for p in scans]
    ahead, behind = np.median([z[0] for z in zones]), np.median([z[1] for z in zones])
    visible = beyond_blind_zones(fmap, seq.poses, zones)
    both = positive & observed
    print(
        f"\nblind zone of the car (median over the scans): {ahead:.2f} m ahead, "
        f"{behind:.2f} m behind"
    )
    print(
        f"positive cells: {positive.sum()}, beyond a blind zone {(positive & visible).sum()}, "
        f"observed {both.sum()} (of those beyond: {(both & visible).sum()})"
    )
    print(
        f"observed positives: median δz {np.median(fmap.channel('dz')[both]):.3f} m, "
        f"median height {np.median(fmap.channel('mu_obs')[both]):+.3f} m"
    )


if __name__ == "__main__":
    main()
