"""A spinning multi-beam LiDAR: beam geometry, the scene index, and one scan as RELLIS-3D rows.

Pure: arrays in, arrays out. :func:`build_scene` bins a world into the tiles the ray caster walks
(``raycast.py``); :func:`scan` casts every beam of one pose and turns first hits into sensor-frame
points with range noise, water dropouts, intensities, range limits and the vehicle's own body
removed. Rows with no return stay in place as (0, 0, 0, 0), labelled void, as in RELLIS-3D.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from terracld.sim.objects import Primitives
from terracld.sim.raycast import cast_rays
from terracld.sim.terrain import Ground, class_id

VOID = class_id("void")
TILE = 4.0  # m, side of the tiles of the scene index


def beam_directions(
    elevations_deg: np.ndarray, columns: int, azimuth_offsets_deg: np.ndarray
) -> np.ndarray:
    """Unit beam directions ``(columns * beams, 3)``: row ``c * beams + b`` is beam ``b`` (top
    first) of column ``c``; column 0 along +x, the columns turning clockwise from above."""
    elev = np.radians(np.asarray(elevations_deg, float))  # (B,)
    beams = len(elev)
    offsets = (
        np.resize(np.radians(np.asarray(azimuth_offsets_deg, float)), beams)
        if len(azimuth_offsets_deg)
        else np.zeros(beams)
    )
    az = -2 * np.pi * np.arange(columns)[:, None] / columns + offsets[None, :]  # (C, B)
    el = np.broadcast_to(elev[None, :], az.shape)
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
    return dirs.reshape(columns * beams, 3)


@dataclass(frozen=True)
class Scene:
    """The world as the ray caster needs it: rasters, tile bounds and binned primitives."""

    floats: np.ndarray  # (6,) x0, y0, cell, tile, world x min, world y min
    tile_max: np.ndarray  # (T, T) m, highest surface of each tile (grass tops included)
    tile_lip: np.ndarray  # (T, T) slope bound (m/m) of the surface in each tile
    starts: np.ndarray  # (T * T + 1,) int64, CSR offsets of each tile's primitives
    items: np.ndarray  # (K,) int64, primitive indices
    height: np.ndarray  # (n, n) m, ground
    top: np.ndarray  # (n, n) m, ground + grass
    classes: np.ndarray  # (n, n) uint16
    objects: Primitives
    grass_extinction: float  # 1/m
    z_ceiling: float  # m, above every surface and object


def build_scene(ground: Ground, objects: Primitives, grass_extinction: float) -> Scene:
    grid = ground.grid
    top = ground.height + ground.grass
    per_tile = int(np.ceil(TILE / grid.cell))
    nt = int(np.ceil(grid.n / per_tile))
    pad = nt * per_tile - grid.n
    # A bilinear sample in a tile may use the next cell over: dilate by one cell first.
    local_max = np.pad(ndimage.maximum_filter(top, size=3), ((0, pad), (0, pad)), mode="edge")
    tile_max = local_max.reshape(nt, per_tile, nt, per_tile).max(axis=(1, 3))  # (T, T)
    gy, gx = np.gradient(top, grid.cell)
    grad = np.pad(
        ndimage.maximum_filter(np.abs(gx) + np.abs(gy), size=3), ((0, pad), (0, pad)), mode="edge"
    )
    tile_lip = grad.reshape(nt, per_tile, nt, per_tile).max(axis=(1, 3))  # (T, T)
    wx0, wy0 = grid.x0 - grid.cell / 2, grid.y0 - grid.cell / 2
    tile = per_tile * grid.cell
    radius = objects.footprint_radius()
    lo_x = np.clip(((objects.centre[:, 0] - radius - wx0) // tile).astype(int), 0, nt - 1)
    hi_x = np.clip(((objects.centre[:, 0] + radius - wx0) // tile).astype(int), 0, nt - 1)
    lo_y = np.clip(((objects.centre[:, 1] - radius - wy0) // tile).astype(int), 0, nt - 1)
    hi_y = np.clip(((objects.centre[:, 1] + radius - wy0) // tile).astype(int), 0, nt - 1)
    cells, prims = [], []
    for k in range(len(objects)):  # a few thousand objects, once per world
        ty, tx = np.mgrid[lo_y[k] : hi_y[k] + 1, lo_x[k] : hi_x[k] + 1]
        cells.append((ty * nt + tx).ravel())
        prims.append(np.full(ty.size, k))
    cell_ids = np.concatenate(cells) if cells else np.zeros(0, int)
    prim_ids = np.concatenate(prims) if prims else np.zeros(0, int)
    order = np.argsort(cell_ids, kind="stable")
    starts = np.zeros(nt * nt + 1, np.int64)
    np.cumsum(np.bincount(cell_ids, minlength=nt * nt), out=starts[1:])
    obj_top = float((objects.centre[:, 2] + objects.half[:, 2]).max()) if len(objects) else 0.0
    return Scene(
        floats=np.array([grid.x0, grid.y0, grid.cell, tile, wx0, wy0]),
        tile_max=tile_max,
        tile_lip=tile_lip,
        starts=starts,
        items=prim_ids[order].astype(np.int64),
        height=np.ascontiguousarray(ground.height),
        top=np.ascontiguousarray(top),
        classes=np.ascontiguousarray(ground.classes),
        objects=objects,
        grass_extinction=grass_extinction,
        z_ceiling=max(float(top.max()), obj_top) + 0.1,
    )


def cast(
    scene: Scene, origin: np.ndarray, dirs_world: np.ndarray, max_range: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each ray: ``t: (R,)`` metres (inf: none), ``labels: (R,)`` uint16,
    ``cosine: (R,)`` of the incidence angle."""
    o = scene.objects
    return cast_rays(
        np.ascontiguousarray(origin, dtype=np.float64),
        np.ascontiguousarray(dirs_world),
        float(max_range),
        np.uint64(seed),
        (scene.floats, scene.tile_max, scene.tile_lip, scene.starts, scene.items),
        (scene.height, scene.top, scene.classes),
        (o.shape, o.centre, o.half, np.cos(o.yaw), np.sin(o.yaw), o.label, o.extinction),
        np.uint16(class_id("grass")),
        float(scene.grass_extinction),
        scene.z_ceiling,
    )


@dataclass(frozen=True)
class SensorModel:
    """What turns first hits into measurements (plain values, from LidarConfig)."""

    min_range: float  # m
    max_range: float  # m
    range_noise: float  # m, std
    dropout: np.ndarray  # (65536,) probability that a return of each class is lost
    intensity: np.ndarray  # (65536,) mean intensity of each class
    intensity_spread: float  # std of log intensity
    reflectivity: np.ndarray  # (65536,) of each class
    detection_threshold: float  # reflectivity * cos(incidence) / range² below which no return
    detection_spread: float  # std of the log of the threshold, return to return
    body_min: np.ndarray  # (3,) m, vehicle box corner in {B}; returns inside are removed
    body_max: np.ndarray  # (3,) m


def scan(
    scene: Scene,
    sensor: SensorModel,
    dirs: np.ndarray,
    lidar_pose: np.ndarray,
    body_from_lidar: np.ndarray,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """One scan from ``lidar_pose: (4, 4)`` of beams ``dirs: (R, 3)``: ``points: (R, 4)``
    float32 (sensor frame; zeros for no return) and ``labels: (R,)`` uint32 (void: no return)."""
    rot, origin = lidar_pose[:3, :3], lidar_pose[:3, 3]
    t, labels, cosine = cast(scene, origin, dirs @ rot.T, sensor.max_range, seed)  # world dirs
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, sensor.range_noise, len(t))
    drop_u = rng.random(len(t))
    log_i = rng.normal(0.0, sensor.intensity_spread, len(t))
    log_thr = rng.normal(0.0, sensor.detection_spread, len(t))
    hit = np.isfinite(t)
    rng_m = np.where(hit, t + noise, 0.0)
    hit &= (rng_m >= sensor.min_range) & (rng_m <= sensor.max_range)
    hit &= drop_u >= sensor.dropout[labels]
    # Received power ~ reflectivity * cos(incidence) / range²: weak echoes are not detected.
    power = sensor.reflectivity[labels] * cosine / np.maximum(rng_m, 1e-3) ** 2
    hit &= power >= sensor.detection_threshold * np.exp(log_thr)
    points = dirs * rng_m[:, None]  # (R, 3) sensor frame
    in_body = points @ body_from_lidar[:3, :3].T + body_from_lidar[:3, 3]  # (R, 3) in {B}
    hit &= ~np.all((in_body > sensor.body_min) & (in_body < sensor.body_max), axis=1)
    out = np.zeros((len(t), 4), np.float32)
    out[hit, :3] = points[hit]
    out[hit, 3] = sensor.intensity[labels[hit]] * np.exp(log_i[hit])
    return out, np.where(hit, labels, VOID).astype(np.uint32)
