"""The learner's process of ``terracld stream --learn``, seen from the loop: started, fed
through a bounded queue, stopped at the end of the drive; a dead learner is noticed, not fatal."""

from __future__ import annotations

import multiprocessing as mp
import queue
from pathlib import Path
from typing import TYPE_CHECKING

from terracld.stream.learner import ERROR_FILE, LEARN_DIR
from terracld.stream.learner_process import learner_main
from terracld.stream.messages import DrivenPose, LoopMessage

if TYPE_CHECKING:
    from terracld.config import TerraConfig

INBOX_SIZE = 120  # key frames waiting for the learner (2 min at 1 Hz); more are dropped
STOP_MARGIN_S = 60.0  # beyond learn.final_round_s: a snapshot in flight at the end, the writes


class LearnerLink:
    """The learner's process and the queue to it; a dead learner is noticed, not fatal."""

    def __init__(self, cfg: TerraConfig, out_dir: Path, prior: Path | None) -> None:
        ctx = mp.get_context("spawn")  # a fresh interpreter: no copied torch threads or locks
        self.inbox = ctx.Queue(maxsize=INBOX_SIZE)
        self.stopping = ctx.Event()  # the drive has ended: the learner's round stops
        self.process = ctx.Process(
            target=learner_main,
            args=(
                cfg.model_dump_json(),
                str(out_dir),
                self.inbox,
                None if prior is None else str(prior),
                self.stopping,
            ),
            name="terracld-learner",
            daemon=True,
        )
        self.process.start()
        self.dropped = 0
        self.death: str | None = None  # why the learner stopped early, once noticed
        self.stopped = False  # told the drive has ended: its end is no death
        self.error_file = out_dir / LEARN_DIR / ERROR_FILE
        self.stop_wait_s = cfg.learn.final_round_s + STOP_MARGIN_S

    def alive(self) -> bool:
        """Whether the learner's process runs; a death before :meth:`stop` is noticed here,
        once, in ``death``."""
        if self.stopped:
            return self.process.is_alive()
        if self.death is None and not self.process.is_alive():
            code = self.process.exitcode
            self.death = f"the learner (pid {self.process.pid}) ended with exit code {code}"
            if self.error_file.is_file():
                self.death += f" ({self.error_file.read_text().strip()})"
        return self.death is None

    def send(self, message: LoopMessage) -> None:
        if not self.alive():
            return
        try:
            self.inbox.put_nowait(message)
        except queue.Full:
            self.dropped += 1

    def stop(self, poses: list[DrivenPose], timeout: float | None = None) -> None:
        """Tell the learner the drive has ended (``poses``: those not sent yet); wait for its
        final round (default ``learn.final_round_s`` and a margin)."""
        running = self.alive()
        self.stopped = True
        timeout = self.stop_wait_s if timeout is None else timeout
        if running:
            self.stopping.set()
            try:
                self.inbox.put(LoopMessage(poses, stop=True), timeout=5.0)
            except queue.Full:
                pass
            self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.inbox.cancel_join_thread()
