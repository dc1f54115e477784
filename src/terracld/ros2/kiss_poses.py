"""A scan's LiDAR pose from the scans, registered by KISS-ICP in arrival order (``--odometry
kiss-icp``): the world is the body frame {B} at the first scan registered, ``T_WL = T_BL ·
T_{L0 L}``, so the body starts at the identity and a level start gives a level world."""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Callable
from typing import Any

import numpy as np

from terracld.errors import TerraError
from terracld.odometry.checks import ScanRejected
from terracld.ros2.poses import JUMP_BACK_S, NoPose

NAME = "KISS-ICP"
STOP_S = 10.0  # s, the registering process's time to end once its pipe closes
POSE, REFUSED, FAILED = "pose", "refused", "failed"  # the registering process's answers


class KissPoses:
    """A scan KISS-ICP refuses is :class:`NoPose`; a stamp ``JUMP_BACK_S`` before the latest
    registered (a recording played again) starts a new odometry, and a new world."""

    name = NAME

    def __init__(
        self,
        make_odometry: Callable[[], Any],  # () -> terracld.odometry.kiss.KissOdometry
        t_body_lidar: np.ndarray,  # (4, 4) T_BL
        rate: float,  # Hz, the LiDAR's: the period before the first scan's successor
    ) -> None:
        self.make_odometry = make_odometry
        self.odometry = make_odometry()
        self.t_body_lidar = t_body_lidar
        self.period_s = 1.0 / rate
        self.last_ns: int | None = None  # stamp of the latest scan registered

    def lidar_pose(self, stamp_ns: int, points: np.ndarray) -> np.ndarray:
        last = self.last_ns
        if last is not None and stamp_ns < last - JUMP_BACK_S * 1e9:
            self.odometry, last = self.make_odometry(), None
        period = (stamp_ns - last) * 1e-9 if last is not None and stamp_ns > last else self.period_s
        try:
            pose = self.odometry.register(points, period)  # (4, 4) T_{L0 L}
        except ScanRejected as error:
            raise NoPose(f"KISS-ICP cannot register it: {error}") from None
        self.last_ns = stamp_ns
        return self.t_body_lidar @ pose

    def close(self) -> None:
        pass


class KissProcess:
    """:class:`KissPoses` in a process of its own: KISS-ICP's C++ keeps Python's lock while it
    registers, which in the node's process would hold up the executor thread."""

    name = NAME

    def __init__(
        self, odometry_kwargs: dict[str, Any], t_body_lidar: np.ndarray, rate: float
    ) -> None:
        ctx = mp.get_context("spawn")  # a fresh interpreter: no copied ROS or torch threads
        self._pipe, child = ctx.Pipe()
        args = (child, odometry_kwargs, t_body_lidar, rate)
        self._process = ctx.Process(target=_serve, args=args, name="terracld-kiss-icp", daemon=True)
        self._process.start()
        child.close()
        self.t_body_lidar = t_body_lidar

    def lidar_pose(self, stamp_ns: int, points: np.ndarray) -> np.ndarray:
        try:
            self._pipe.send((stamp_ns, np.ascontiguousarray(points[:, :3])))
            kind, answer = self._pipe.recv()
        except (EOFError, OSError):
            code = self._process.exitcode
            raise TerraError(f"KISS-ICP's process ended (exit code {code})") from None
        if kind == REFUSED:
            raise NoPose(answer)
        if kind == FAILED:
            raise TerraError(f"KISS-ICP failed: {answer}")
        return answer

    def close(self) -> None:
        """End the registering process (it ends when its pipe closes)."""
        self._pipe.close()
        self._process.join(STOP_S)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


def _serve(pipe: Any, odometry_kwargs: dict[str, Any], t_body_lidar: np.ndarray, rate: float):
    from terracld.odometry.kiss import KissOdometry

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group; the node ends it
    poses = KissPoses(lambda: KissOdometry(**odometry_kwargs), t_body_lidar, rate)
    while True:
        try:
            stamp_ns, points = pipe.recv()
        except EOFError:
            return
        try:
            pipe.send((POSE, poses.lidar_pose(stamp_ns, points)))
        except NoPose as error:
            pipe.send((REFUSED, str(error)))
        except Exception as error:  # the node ends with it, in one line
            pipe.send((FAILED, f"{type(error).__name__}: {error}"))
            return
