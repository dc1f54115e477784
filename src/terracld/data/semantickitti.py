"""The SemanticKITTI layout (Behley et al. 2019).

``ROOT/sequences/SS/velodyne/NNNNNN.bin``, ``ROOT/sequences/SS/labels/NNNNNN.label``,
``ROOT/sequences/SS/poses.txt``, ``ROOT/sequences/SS/calib.txt``. Its poses are those of the
left camera; with a ``Tr`` line in calib.txt (velodyne -> camera) they are turned into LiDAR
poses, ``T_lidar = Tr^-1 · T_cam · Tr``, as SemanticKITTI's own tools do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.data.base import FolderSequence, NamedSequences, log, register_reader
from terracld.data.poses import check_rigid
from terracld.errors import InputError


def read_velo_to_cam(path: Path) -> np.ndarray | None:
    """``Tr`` (4, 4) from a KITTI calib.txt, or None when the file or the line is absent."""
    if not path.exists():
        return None
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (byte {exc.start} is not UTF-8)") from None
    for line in text.splitlines():
        key, _, values = line.partition(":")
        if key.strip() == "Tr":
            numbers = values.split()
            if len(numbers) != 12:
                raise InputError(path, f"Tr has {len(numbers)} values, expected 12")
            tr = np.eye(4)
            try:
                tr[:3, :] = np.asarray(numbers, dtype=np.float64).reshape(3, 4)
            except ValueError:
                raise InputError(path, "Tr holds something that is not a number") from None
            problem = check_rigid(tr)
            if problem is not None:
                raise InputError(path, f"Tr {problem}")
            return tr
    return None


class SemanticKittiDataset(NamedSequences):
    """``ROOT/sequences/SS`` folders (``ROOT`` may be the ``sequences`` folder itself)."""

    layout = "semantickitti"

    def find_sequences(self, root: Path) -> dict[str, Path]:
        base = root / "sequences" if (root / "sequences").is_dir() else root
        dirs = {
            p.name: p for p in sorted(base.iterdir()) if p.is_dir() and (p / "velodyne").is_dir()
        }
        if not dirs:
            raise InputError(root, "no SemanticKITTI sequence here (no sequences/SS/velodyne)")
        return dirs

    def sequence(self, name: str) -> FolderSequence:
        path = self.sequence_path(name)
        tr = read_velo_to_cam(path / "calib.txt")
        if tr is None:
            what = "no Tr line" if (path / "calib.txt").exists() else "not found"
            log.warning(
                "%s: %s (velodyne -> camera); poses.txt is read as the LiDAR's poses",
                path / "calib.txt",
                what,
            )

        def to_lidar(poses: np.ndarray) -> np.ndarray:
            if tr is None:
                return poses
            return np.linalg.inv(tr) @ poses @ tr  # (S, 4, 4)

        return FolderSequence.open(
            name,
            path,
            scan_dir=path / "velodyne",
            label_dir=path / "labels",
            poses_path=path / "poses.txt",
            keep_padding=self.keep_padding,
            pose_transform=to_lidar,
        )


@register_reader("semantickitti")
def open_semantickitti(root: Path, **options: object) -> SemanticKittiDataset:
    return SemanticKittiDataset(root, **options)  # type: ignore[arg-type]
