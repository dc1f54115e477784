"""Exact ray casting against a heightfield with grass and analytic primitives (numba).

A ray walks the world's square tiles in order (2D DDA, Amanatides & Woo 1987). In each tile it tests
the primitives binned there (a 2D spatial hash) and, where the ray is not above the tile's highest
surface, marches the heightfield: sphere-tracing-like steps bounded by the tile's Lipschitz
constant, a bisection to refine a crossing. The first surface met is the grass top (ground + grass
height); inside grass and vegetation primitives a return happens after an exponentially distributed
path, unless the ground or the exit comes first. Randomness is a hash of (seed, ray, object).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from terracld.sim.objects import CYLINDER, ELLIPSOID

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_SALT_GRASS = np.uint64(0x5F3759DF)
_INF = np.inf
_BISECT = 12  # bisection steps refining a surface crossing (cell / 4096)


@nb.njit(cache=True, inline="always")
def hash_u01(seed: np.uint64, a: np.uint64, b: np.uint64) -> float:
    """A uniform number in (0, 1) from three integers (splitmix64 finaliser)."""
    z = seed + a * _GOLDEN + b * _MIX2 + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True, inline="always")
def _bilerp(r: np.ndarray, x0: float, y0: float, cell: float, x: float, y: float) -> float:
    n = r.shape[0]
    u = min(max((x - x0) / cell, 0.0), n - 1.000001)
    v = min(max((y - y0) / cell, 0.0), n - 1.000001)
    j = int(u)
    i = int(v)
    fu = u - j
    fv = v - i
    a = r[i, j] * (1.0 - fu) + r[i, j + 1] * fu
    b = r[i + 1, j] * (1.0 - fu) + r[i + 1, j + 1] * fu
    return a * (1.0 - fv) + b * fv


@nb.njit(cache=True)
def _interval(k, ox, oy, oz, dx, dy, dz, shape, centre, half, cos_yaw, sin_yaw):
    """Entry and exit ray parameters of primitive ``k`` (entry > exit: missed)."""
    px = ox - centre[k, 0]
    py = oy - centre[k, 1]
    pz = oz - centre[k, 2]
    if shape[k] == ELLIPSOID:
        ax, ay, az = half[k, 0], half[k, 1], half[k, 2]
        qx, qy, qz = px / ax, py / ay, pz / az
        ex, ey, ez = dx / ax, dy / ay, dz / az
        a = ex * ex + ey * ey + ez * ez
        b = qx * ex + qy * ey + qz * ez
        c = qx * qx + qy * qy + qz * qz - 1.0
        disc = b * b - a * c
        if disc < 0.0:
            return _INF, -_INF
        s = math.sqrt(disc)
        return (-b - s) / a, (-b + s) / a
    if shape[k] == CYLINDER:
        r = half[k, 0]
        a = dx * dx + dy * dy
        b = px * dx + py * dy
        c = px * px + py * py - r * r
        if a < 1e-12:
            if c > 0.0:
                return _INF, -_INF
            t0, t1 = -_INF, _INF
        else:
            disc = b * b - a * c
            if disc < 0.0:
                return _INF, -_INF
            s = math.sqrt(disc)
            t0, t1 = (-b - s) / a, (-b + s) / a
        hz = half[k, 2]
        if abs(dz) < 1e-12:
            if abs(pz) > hz:
                return _INF, -_INF
            return t0, t1
        ta = (-hz - pz) / dz
        tb = (hz - pz) / dz
        return max(t0, min(ta, tb)), min(t1, max(ta, tb))
    # BOX: slabs in the box's own frame (yawed about z)
    c, s = cos_yaw[k], sin_yaw[k]
    lp = (c * px + s * py, -s * px + c * py, pz)
    ld = (c * dx + s * dy, -s * dx + c * dy, dz)
    t0, t1 = -_INF, _INF
    for axis in range(3):
        h = half[k, axis]
        if abs(ld[axis]) < 1e-12:
            if abs(lp[axis]) > h:
                return _INF, -_INF
            continue
        ta = (-h - lp[axis]) / ld[axis]
        tb = (h - lp[axis]) / ld[axis]
        t0 = max(t0, min(ta, tb))
        t1 = min(t1, max(ta, tb))
    return t0, t1


@nb.njit(cache=True)
def _refine(lo, hi, ox, oy, oz, dx, dy, dz, surf, x0, y0, cell):
    """Bisect [lo, hi] (ray above ``surf`` at lo, below at hi) to the crossing."""
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        if oz + dz * mid - _bilerp(surf, x0, y0, cell, ox + dx * mid, oy + dy * mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return hi


@nb.njit(cache=True)
def _march(t0, t1, t_limit, ray, lip, land, grass_label, grass_ext, u_grass):
    """Terrain along [t0, t1]: (t_hit or inf, label, t where marching resumes)."""
    ox, oy, oz, dx, dy, dz = ray
    height, top, classes, x0, y0, cell = land
    dxy = math.sqrt(dx * dx + dy * dy)
    min_step = 0.5 * cell
    t = t0
    t_prev = t0
    d = oz + dz * t - _bilerp(top, x0, y0, cell, ox + dx * t, oy + dy * t)
    while True:
        if d <= 0.0:
            if t > t0:
                t = _refine(t_prev, t, ox, oy, oz, dx, dy, dz, top, x0, y0, cell)
            x, y = ox + dx * t, oy + dy * t
            g = _bilerp(top, x0, y0, cell, x, y) - _bilerp(height, x0, y0, cell, x, y)
            if g < 0.02 or grass_ext <= 0.0:  # bare ground (or grass that stops every ray)
                i = min(max(math.floor((y - y0) / cell + 0.5), 0), classes.shape[0] - 1)
                j = min(max(math.floor((x - x0) / cell + 0.5), 0), classes.shape[1] - 1)
                return t, classes[i, j], t
            return _in_grass(t, t_limit, ray, land, grass_label, -math.log(u_grass) / grass_ext)
        if t >= t1:
            return _INF, 0, t1
        step = d / (lip * dxy + max(0.0, -dz) + 1e-9)
        t_prev = t
        t = min(t + max(min_step, 0.9 * step), t1)
        d = oz + dz * t - _bilerp(top, x0, y0, cell, ox + dx * t, oy + dy * t)


@nb.njit(cache=True)
def _in_grass(t_e, t_limit, ray, land, grass_label, free):
    """Inside the grass from ``t_e``: return after ``free`` metres, or hit the ground first."""
    ox, oy, oz, dx, dy, dz = ray
    height, top, classes, x0, y0, cell = land
    step = min(0.05, 0.25 * cell)
    t = t_e
    t_hit = t_e + free
    while t < min(t_hit, t_limit):
        t_prev = t
        t = min(t + step, t_hit)
        x, y, z = ox + dx * t, oy + dy * t, oz + dz * t
        if z <= _bilerp(height, x0, y0, cell, x, y):
            tg = _refine(t_prev, t, ox, oy, oz, dx, dy, dz, height, x0, y0, cell)
            x, y = ox + dx * tg, oy + dy * tg
            i = min(max(math.floor((y - y0) / cell + 0.5), 0), classes.shape[0] - 1)
            j = min(max(math.floor((x - x0) / cell + 0.5), 0), classes.shape[1] - 1)
            return tg, classes[i, j], tg
        if z > _bilerp(top, x0, y0, cell, x, y):  # left the grass: march on from here
            return _INF, 0, t
    if t_hit <= t_limit:
        return t_hit, grass_label, t_hit
    return _INF, 0, t_limit


@nb.njit(cache=True)
def _terrain_cos(height, x0, y0, cell, x, y, dx, dy, dz):
    """|cos| of the angle between the ray and the ground's normal at (x, y)."""
    e = 0.5 * cell
    gx = (_bilerp(height, x0, y0, cell, x + e, y) - _bilerp(height, x0, y0, cell, x - e, y)) / (
        2 * e
    )
    gy = (_bilerp(height, x0, y0, cell, x, y + e) - _bilerp(height, x0, y0, cell, x, y - e)) / (
        2 * e
    )
    return abs(-gx * dx - gy * dy + dz) / math.sqrt(gx * gx + gy * gy + 1.0)


@nb.njit(cache=True)
def _object_cos(k, x, y, z, dx, dy, dz, shape, centre, half, cos_yaw, sin_yaw):
    """|cos| of the angle between the ray and solid primitive ``k``'s normal at (x, y, z)."""
    px, py, pz = x - centre[k, 0], y - centre[k, 1], z - centre[k, 2]
    if shape[k] == ELLIPSOID:
        nx, ny, nz = px / half[k, 0] ** 2, py / half[k, 1] ** 2, pz / half[k, 2] ** 2
    elif shape[k] == CYLINDER:
        if abs(pz) < half[k, 2] * (1.0 - 1e-6):
            nx, ny, nz = px, py, 0.0
        else:
            nx, ny, nz = 0.0, 0.0, 1.0
    else:
        c, s = cos_yaw[k], sin_yaw[k]
        lx, ly = c * px + s * py, -s * px + c * py
        fx, fy, fz = abs(lx) / half[k, 0], abs(ly) / half[k, 1], abs(pz) / half[k, 2]
        if fx >= fy and fx >= fz:
            nx, ny, nz = c, s, 0.0
        elif fy >= fz:
            nx, ny, nz = -s, c, 0.0
        else:
            nx, ny, nz = 0.0, 0.0, 1.0
    norm = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    return abs(nx * dx + ny * dy + nz * dz) / norm


@nb.njit(cache=True, inline="always")
def _slab(o, d, lo, size, t_in, t_out):
    """[t_in, t_out] cut to where ``lo <= o + d * t <= lo + size`` (one axis; empty: inf, -inf)."""
    if abs(d) < 1e-12:
        if o < lo or o > lo + size:
            return _INF, -_INF
        return t_in, t_out
    ta, tb = (lo - o) / d, (lo + size - o) / d
    return max(t_in, min(ta, tb)), min(t_out, max(ta, tb))


@nb.njit(cache=True)
def _cast_one(ray, t_max, seed, index, tiles, ground, prims, grass_label, grass_ext, z_ceiling):
    ox, oy, oz, dx, dy, dz = ray
    scene_f, tile_max, tile_lip, starts, items = tiles
    height, top, classes = ground
    shape, centre, half, cos_yaw, sin_yaw, label, extinction = prims
    x0, y0, cell, tile, wx0, wy0 = (
        scene_f[0],
        scene_f[1],
        scene_f[2],
        scene_f[3],
        scene_f[4],
        scene_f[5],
    )
    nt = tile_max.shape[0]
    wsize = nt * tile
    t_in, t_out = _slab(ox, dx, wx0, wsize, 0.0, t_max)  # clip the ray to the world square
    t_in, t_out = _slab(oy, dy, wy0, wsize, t_in, t_out)
    if t_in >= t_out:
        return _INF, 0, 1.0
    t = t_in
    px, py = ox + dx * (t + 1e-9), oy + dy * (t + 1e-9)
    tx = min(max(int((px - wx0) / tile), 0), nt - 1)
    ty = min(max(int((py - wy0) / tile), 0), nt - 1)
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    nx_t = ((wx0 + (tx + (1 if dx > 0 else 0)) * tile) - ox) / dx if abs(dx) > 1e-12 else _INF
    ny_t = ((wy0 + (ty + (1 if dy > 0 else 0)) * tile) - oy) / dy if abs(dy) > 1e-12 else _INF
    ddx = tile / abs(dx) if abs(dx) > 1e-12 else _INF
    ddy = tile / abs(dy) if abs(dy) > 1e-12 else _INF
    land = (height, top, classes, x0, y0, cell)
    u_grass = hash_u01(seed, np.uint64(index), _SALT_GRASS)
    best_t, best_label, best_k = _INF, 0, -1  # best_k: primitive hit, -2 the terrain
    t_terrain = t  # where terrain marching resumes
    terrain_done = False
    while t < min(t_out, best_t):
        t_next = min(nx_t, ny_t, t_out)
        cell_id = ty * nt + tx
        for q in range(starts[cell_id], starts[cell_id + 1]):
            k = items[q]
            a, b = _interval(k, ox, oy, oz, dx, dy, dz, shape, centre, half, cos_yaw, sin_yaw)
            if a > b or b < 0.0:
                continue
            a = max(a, 0.0)
            volume = extinction[k] != _INF
            if volume:
                free = -math.log(hash_u01(seed, np.uint64(index), np.uint64(k + 1))) / extinction[k]
                if free >= b - a:
                    continue  # passed through the vegetation
                a += free
            if a < best_t:
                best_t, best_label, best_k = a, label[k], -1 if volume else k
        if not terrain_done:
            seg_end = min(t_next, best_t)
            z_low = min(oz + dz * max(t, t_terrain), oz + dz * seg_end)
            if seg_end > t_terrain and z_low <= tile_max[ty, tx]:
                th, lab, t_terrain = _march(
                    max(t, t_terrain),
                    seg_end,
                    min(best_t, t_out),
                    ray,
                    tile_lip[ty, tx],
                    land,
                    grass_label,
                    grass_ext,
                    u_grass,
                )
                if th < _INF:
                    terrain_done = True
                    if th < best_t:
                        best_t, best_label, best_k = th, lab, -2
        if best_t <= t_next:
            break
        if dz >= 0.0 and oz + dz * t_next > z_ceiling:
            break  # climbing above everything in the world
        if nx_t < ny_t:
            tx += sx
            t = nx_t
            nx_t += ddx
        else:
            ty += sy
            t = ny_t
            ny_t += ddy
        if tx < 0 or ty < 0 or tx >= nt or ty >= nt:
            break
    cosine = 1.0  # vegetation volumes scatter as if facing the beam
    if best_t < _INF and best_k == -2:
        cosine = _terrain_cos(height, x0, y0, cell, ox + dx * best_t, oy + dy * best_t, dx, dy, dz)
    elif best_t < _INF and best_k >= 0:
        cosine = _object_cos(
            best_k,
            ox + dx * best_t,
            oy + dy * best_t,
            oz + dz * best_t,
            dx,
            dy,
            dz,
            shape,
            centre,
            half,
            cos_yaw,
            sin_yaw,
        )
    return best_t, best_label, cosine


@nb.njit(cache=True, parallel=True)
def cast_rays(origin, dirs, t_max, seed, tiles, ground, prims, grass_label, grass_ext, z_ceiling):
    """First hit of every unit ray ``dirs: (R, 3)`` from ``origin: (3,)``: ``t: (R,)`` m (inf:
    none), ``labels: (R,)`` ids, ``cosine: (R,)`` of the incidence (1 in vegetation)."""
    n = dirs.shape[0]
    t_out = np.empty(n)
    lab_out = np.zeros(n, dtype=np.uint16)
    cos_out = np.ones(n)
    for r in nb.prange(n):
        ray = (origin[0], origin[1], origin[2], dirs[r, 0], dirs[r, 1], dirs[r, 2])
        t, lab, cosine = _cast_one(
            ray, t_max, seed, r, tiles, ground, prims, grass_label, grass_ext, z_ceiling
        )
        t_out[r] = t
        lab_out[r] = lab
        cos_out[r] = cosine
    return t_out, lab_out, cos_out
