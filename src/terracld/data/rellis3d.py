"""The RELLIS-3D layout (Jiang et al. 2021).

``ROOT/SEQ/os1_cloud_node_kitti_bin/NNNNNN.bin``, ``ROOT/SEQ/os1_cloud_node_semantickitti_label_id/
NNNNNN.label``, ``ROOT/SEQ/poses.txt`` (KITTI convention, LiDAR poses), ``ROOT/SEQ/calib.txt``.
``ROOT`` may also be a single sequence folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.data.base import FolderSequence, NamedSequences, register_reader
from terracld.errors import InputError
from terracld.io import atomic_write_bytes, require_complete

SCAN_DIR = "os1_cloud_node_kitti_bin"
LABEL_DIR = "os1_cloud_node_semantickitti_label_id"
POSES = "poses.txt"
CALIB = "calib.txt"


class Rellis3DDataset(NamedSequences):
    """A folder of RELLIS-3D sequences."""

    layout = "rellis3d"

    def find_sequences(self, root: Path) -> dict[str, Path]:
        require_complete(root, "dataset")
        if (root / SCAN_DIR).is_dir():  # ROOT is itself a sequence
            return {root.name: root}
        dirs = {p.name: p for p in sorted(root.iterdir()) if p.is_dir() and (p / SCAN_DIR).is_dir()}
        if not dirs:
            raise InputError(root, f"no RELLIS-3D sequence here (no SEQ/{SCAN_DIR} folder)")
        return dirs

    def sequence(self, name: str) -> FolderSequence:
        path = self.sequence_path(name)
        return FolderSequence.open(
            name,
            path,
            scan_dir=path / SCAN_DIR,
            label_dir=path / LABEL_DIR,
            poses_path=path / POSES,
            keep_padding=self.keep_padding,
        )


@register_reader("rellis3d")
def open_rellis3d(root: Path, **options: object) -> Rellis3DDataset:
    return Rellis3DDataset(root, **options)  # type: ignore[arg-type]


def write_frame(
    seq_dir: Path, index: int, points: np.ndarray, labels: np.ndarray | None = None
) -> None:
    """Write one scan (``points: (N, 4)`` float32) and, if given, its labels, atomically."""
    name = f"{index:06d}"
    atomic_write_bytes(
        seq_dir / SCAN_DIR / f"{name}.bin", np.ascontiguousarray(points, dtype="<f4").tobytes()
    )
    if labels is not None:
        atomic_write_bytes(
            seq_dir / LABEL_DIR / f"{name}.label",
            np.ascontiguousarray(labels, dtype="<u4").tobytes(),
        )
