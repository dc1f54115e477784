r"""Draw the picture of ``docs/stream.md``: one frame of a ``terracld stream --bag`` bag, as seen.

Reads the bag back with rosbags (no ROS install) and draws, for the chosen frame, what RViz 2 or
Foxglove show — the ``/terracld/levels`` occupancy grid with the ``/terracld/points`` scan put
into the map frame through ``/tf`` and the vehicle's frame — beside every layer of
``/terracld/grid_map``, each north-up in metres of the map frame.

    python benchmarks/stream_layers_picture.py OUT/drive --frame 30 \
        --config OUT/config.yaml --out docs/images/stream_layers.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def read_frame(bag: Path, k: int) -> dict:
    """The k-th message of every topic of ``bag``."""
    from rosbags.highlevel import AnyReader

    from terracld.stream.rosbag_out import typestore

    seen: dict[str, int] = {}
    got: dict = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, _, raw in reader.messages():
            i = seen.get(conn.topic, 0)
            seen[conn.topic] = i + 1
            if i == k:
                got[conn.topic] = reader.deserialize(raw, conn.msgtype)
    return got


def transform_matrix(t) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    q = t.transform.rotation
    out[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    v = t.transform.translation
    out[:3, 3] = v.x, v.y, v.z
    return out


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from terracld.config import load_config
    from terracld.evaluation.level_pictures import LEVEL_COLOURS
    from terracld.stream.export import level_colours
    from terracld.stream.rosbag_out import from_grid_map_layer

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--frame", type=int, default=0, help="k-th frame of the bag")
    parser.add_argument("--out", type=Path, default=Path("stream_layers.png"))
    parser.add_argument("--config", type=Path, default=None, help="the stream's config.yaml")
    args = parser.parse_args()
    msgs = read_frame(args.bag, args.frame)
    occ, gm = msgs["/terracld/levels"], msgs["/terracld/grid_map"]
    cloud, tf = msgs["/terracld/points"], msgs["/tf"]
    n, r = occ.info.width, occ.info.resolution
    x0, y0 = occ.info.origin.position.x, occ.info.origin.position.y
    extent = (x0, x0 + n * r, y0, y0 + n * r)
    grid = occ.data.reshape(n, n).T  # [i, j], i along x
    level = np.select([grid == 0, grid == 50, grid == 100], [0, 1, 2], 255).astype(np.uint8)
    frames = {(t.header.frame_id, t.child_frame_id): transform_matrix(t) for t in tf.transforms}
    map_base = frames[("map", "base_link")]
    map_lidar = map_base @ frames[("base_link", "lidar")]
    pts = cloud.data.view("<f4").reshape(cloud.width, 4)
    world = pts[:, :3] @ map_lidar[:3, :3].T + map_lidar[:3, 3]
    inside = (world[:, 0] >= extent[0]) & (world[:, 0] < extent[1])
    inside &= (world[:, 1] >= extent[2]) & (world[:, 1] < extent[3])

    fig = plt.figure(figsize=(18, 8.2), layout="constrained")
    spec = fig.add_gridspec(3, 7)
    ax = fig.add_subplot(spec[:, :3])
    ax.imshow(np.swapaxes(level_colours(level), 0, 1), origin="lower", extent=extent)
    ax.scatter(world[inside, 0], world[inside, 1], s=0.3, c=world[inside, 2], cmap="Greys_r")
    vehicle = load_config(args.config).vehicle  # the footprint, as the Foxglove box
    half = np.array([vehicle.length, vehicle.width]) / 2
    corners = half * np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]])  # (5, 2)
    body = corners @ map_base[:2, :2].T + map_base[:2, 3]
    ax.plot(body[:, 0], body[:, 1], color="#1f4fd8", lw=2)
    ax.arrow(*map_base[:2, 3], *(1.5 * map_base[:2, 0]), width=0.12, color="#1f4fd8")
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=rgb, label=name) for rgb, name in LEVEL_COLOURS.values()
    ]
    ax.legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.9)
    ax.set_title("/terracld/levels + /terracld/points (map frame, via /tf); base_link blue")
    ax.set_xlabel("map x (m)")
    ax.set_ylabel("map y (m)")
    for k, (name, layer) in enumerate(zip(gm.layers, gm.data, strict=True)):
        sub = fig.add_subplot(spec[k // 4, 3 + k % 4])
        values = from_grid_map_layer(layer.data, n)
        style = {"cmap": "viridis"}
        if name == "level":  # the levels' own colours, fixed scale
            rgb = [LEVEL_COLOURS[v][0] for v in sorted(LEVEL_COLOURS) if v != 255]
            style = {"cmap": ListedColormap(rgb), "vmin": -0.5, "vmax": len(rgb) - 0.5}
        elif name == "class":
            style = {"cmap": "tab10", "vmin": -0.5, "vmax": 9.5}
        image = sub.imshow(values.T, origin="lower", extent=extent, **style)
        fig.colorbar(image, ax=sub, shrink=0.8)
        sub.set_title(f"grid_map: {name}", fontsize=9)
        sub.set_xticks([])
        sub.set_yticks([])
    stamp = occ.header.stamp.sec + occ.header.stamp.nanosec * 1e-9
    fig.suptitle(f"{args.bag.name}, frame {args.frame} of the bag, t = {stamp:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
