"""A level world frame (data/level.py): detection of a tilted frame and its levelling."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import straight_poses, write_rellis_sequence
from terracld.config import load_config
from terracld.data.factory import open_from_config
from terracld.data.level import drive_up, level_poses, levelling_rotation, tilt_of, tilt_poses


@pytest.mark.parametrize("up", [(0.0, 0.0, 1.0), (0.3, -0.2, 0.93), (1.0, 0.0, 0.0), (0, 0, -1)])
def test_levelling_rotation_takes_up_to_z(up):
    u = np.asarray(up, float) / np.linalg.norm(up)
    rot = levelling_rotation(u)
    np.testing.assert_allclose(rot[:3, :3] @ u, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot[:3, :3].T @ rot[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(rot[:3, :3]) == pytest.approx(1.0)


def test_a_tilted_drive_is_found_and_levelled_back():
    poses = straight_poses(20, 0.5)
    tilted = tilt_poses(poses, math.radians(10.0), axis=(0.0, 1.0, 0.0))
    assert math.degrees(tilt_of(drive_up(tilted))) == pytest.approx(10.0)
    levelled, tilt, done = level_poses(tilted, None, "auto", math.radians(5.0))
    assert done and math.degrees(tilt) == pytest.approx(10.0)
    np.testing.assert_allclose(levelled, poses, atol=1e-9)  # a tilt about y: undone exactly
    _, _, done = level_poses(tilt_poses(poses, math.radians(3.0)), None, "auto")
    assert not done  # within the 5° tolerance: a hillside, not a tilted frame
    assert level_poses(tilted, None, "never")[2] is False
    # a mounting pitched 10° down on a level drive is no tilt of the frame
    t_bl = np.eye(4)
    t_bl[:3, :3] = tilt_poses(np.eye(4)[None], math.radians(10.0), (0.0, 1.0, 0.0))[0, :3, :3]
    lidar = poses @ t_bl
    assert tilt_of(drive_up(lidar, t_bl)) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="levelling mode"):
        level_poses(poses, None, "sometimes")


def test_readers_level_a_tilted_sequence_and_say_so(tmp_path: Path, caplog):
    tilted = tilt_poses(straight_poses(4), math.radians(12.0), axis=(1.0, 0.0, 0.0))
    write_rellis_sequence(tmp_path, poses=tilted, n_frames=4)
    cfg = load_config()
    with caplog.at_level(logging.WARNING, logger="terracld.data"):
        seq = open_from_config(tmp_path, cfg.data).sequence("00000")
    assert any("tilted 12.0°" in r.getMessage() for r in caplog.records)
    np.testing.assert_allclose(seq.poses, straight_poses(4), atol=1e-9)
    np.testing.assert_allclose(seq.frame(2).pose, straight_poses(4)[2], atol=1e-9)
    never = load_config(None, ["data.level_world=never"])
    np.testing.assert_allclose(
        open_from_config(tmp_path, never.data).sequence("00000").poses, tilted
    )


def test_commands_say_that_they_level_a_tilted_frame(tmp_path: Path):
    import subprocess

    tilted = tilt_poses(straight_poses(4), math.radians(12.0), axis=(0.0, 1.0, 0.0))
    write_rellis_sequence(tmp_path, poses=tilted, n_frames=4)

    def info(*extra: str) -> subprocess.CompletedProcess:
        from conftest import run_terracld

        return run_terracld("info", tmp_path, *extra)

    said = info()
    assert said.returncode == 0 and "tilted 12.0°" in said.stderr, said.stderr
    quiet = info("--set", "data.level_world=never")
    assert quiet.returncode == 0 and "tilted" not in quiet.stderr
