"""On-disk format of the feature maps F_t: one compressed ``.npz`` per frame, and its reader.

A folder written by ``terracld build-maps`` holds ``config.yaml`` (the resolved configuration),
``F_NNNNNN.npz`` for each frame NNNNNN, and, with ``--png``, ``png/F_NNNNNN.png``.

Each ``F_NNNNNN.npz`` (a zip of ``.npy`` arrays, as ``numpy.savez`` writes, or deflated as
``numpy.savez_compressed`` does with ``terrain.compress_maps``; ``numpy.load`` reads either, no
pickled objects) holds:

=============== =============== ==========================================================
key             dtype, shape    meaning
=============== =============== ==========================================================
``version``     int64 ()        format version, 1
``features``    float32 (C,H,W) the channels, ``features[c, i, j]``; i along world x, j along y
``channels``    str (C,)        channel names (:data:`~terracld.mapping.features.CHANNELS`,
                                or :data:`~terracld.mapping.bev.BEV_CHANNELS`)
``kind``        str ()          terrain model: ``full``, ``s_bev`` or ``m_bev``
``x0``, ``y0``  float64 ()      m, world x, y of the corner of cell (0, 0)
``cell_size``   float64 ()      m
``frame``       int64 ()        frame number in its sequence
``pose``        float64 (4, 4)  the LiDAR's pose (sensor -> world) at this frame
``z_ground``    float64 ()      m, world z of the vehicle's ground point; heights in
                                ``features`` are relative to it
=============== =============== ==========================================================

The reader also takes ``float16`` features and returns them as float32.
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terracld.errors import InputError
from terracld.io import atomic_path, require_complete
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import FeatureMap

FORMAT_VERSION = 1


def map_filename(frame: int) -> str:
    return f"F_{frame:06d}.npz"


@dataclass(frozen=True)
class StoredFeatureMap(FeatureMap):
    """A feature map read back from disk, with the frame it belongs to."""

    kind: str  # terrain model that made it
    frame: int  # frame number in its sequence
    pose: np.ndarray  # (4, 4) the LiDAR's pose, sensor -> world


def save_feature_map(
    path: str | Path,
    fmap: FeatureMap,
    kind: str,
    frame: int,
    pose: np.ndarray,
    compress: bool = False,
) -> Path:
    """Write ``fmap`` atomically to ``path`` (``.npz``, deflated with ``compress``); returns it."""
    path = Path(path)
    g = fmap.grid
    with atomic_path(path) as tmp:
        _write_npz(
            tmp,
            compress,
            version=np.int64(FORMAT_VERSION),
            features=fmap.features.astype(np.float32),
            channels=np.array(fmap.channels),
            kind=np.array(kind),
            x0=np.float64(g.x0),
            y0=np.float64(g.y0),
            cell_size=np.float64(g.cell_size),
            frame=np.int64(frame),
            pose=np.asarray(pose, np.float64),
            z_ground=np.float64(fmap.z_ground),
        )
    return path


def _write_npz(path: Path, compress: bool, **arrays: np.ndarray) -> None:
    """``numpy.savez``, or with ``compress`` ``numpy.savez_compressed`` at deflate level 1."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method, compresslevel=1 if compress else None) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)


def load_feature_map(path: str | Path) -> StoredFeatureMap:
    """Read a ``F_NNNNNN.npz``; features come back as float32."""
    path = Path(path)
    require_complete(path.parent, "feature-map folder")
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["version"])
            if version != FORMAT_VERSION:
                raise InputError(path, f"feature map format {version}, expected {FORMAT_VERSION}")
            features = z["features"].astype(np.float32)  # (C, H, W)
            channels = tuple(str(c) for c in z["channels"])
            n = features.shape[-1]
            grid = LocalGrid(float(z["x0"]), float(z["y0"]), float(z["cell_size"]), n)
            return StoredFeatureMap(
                features,
                channels,
                grid,
                float(z["z_ground"]),
                kind=str(z["kind"]),
                frame=int(z["frame"]),
                pose=z["pose"].copy(),
            )
    except FileNotFoundError:
        raise InputError(path, "feature map not found") from None
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        # a torn or foreign file (zipfile, zlib and numpy's format errors)
        raise InputError(path, f"not a terracld feature map ({exc})") from None


def list_feature_maps(folder: str | Path) -> list[Path]:
    """The ``F_NNNNNN.npz`` files of a build-maps folder, in frame order."""
    return sorted(Path(folder).glob("F_[0-9]*.npz"))
