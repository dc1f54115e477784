"""Training throughput (windows/s) at the paper's configuration, and the projected wall time.

Synthetic feature maps (8 channels, 200 x 200) stand in for F_t: the cost of a step does not
depend on the values. The queue is filled first, so L_cont runs against all 81 920 entries as
it does after the first epochs. Prints windows/s of the data pipeline, of the step alone and
of both, and the projected time of ``epochs x key_frames x windows_per_frame`` windows.

    .venv/bin/python benchmarks/train_speed.py [--threads 2] [--steps 6] [--set K=V ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.utils.data import DataLoader

from terracld.config import load_config
from terracld.labels.dataset import make_window_dataset
from terracld.learning.build import learner_args, make_learner, make_store
from terracld.learning.step import train_step
from terracld.learning.trainer import Trainer

CHANNELS = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--frames", type=int, default=8, help="synthetic maps held (not timed)")
    ap.add_argument("--epoch", action="store_true", help="also time one real epoch (Trainer)")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    if a.epoch:
        a.frames = max(a.frames, load_config(overrides=a.set).learning.key_frames)
    torch.set_num_threads(a.threads)
    cfg = load_config(overrides=a.set)
    n, lc = cfg.grid.n_cells, cfg.learning
    rng = np.random.default_rng(0)
    feats = [rng.normal(size=(len(CHANNELS), n, n)).astype(np.float32) for _ in range(a.frames)]
    for f in feats:
        f[-1] = 1.0
    pos = [np.zeros((n, n), bool) for _ in feats]
    for p in pos:
        p[n // 2 - 5 : n // 2 + 5] = True
    dataset = make_window_dataset(feats, pos, CHANNELS, cfg)
    torch.manual_seed(0)
    core = make_learner(**learner_args(cfg, len(CHANNELS)))
    store = make_store(np.stack(pos), lc.k)
    trainer = Trainer(core, store, dataset, lc, cfg.patch.m, torch.device("cpu"))
    core.queue_labels.copy_(torch.randint(0, lc.k, core.queue_labels.shape))  # a full queue
    core.prototypes_seeded.fill_(True)
    params = trainer.step_params(lc.epochs - 1)  # supervised L_cont (warm-up costs the same)
    loader = DataLoader(dataset, batch_size=lc.batch_size, shuffle=True, num_workers=0)

    batches, tic = [], time.perf_counter()
    for batch in loader:
        batches.append(batch)
        if len(batches) == a.steps + 1:
            break
    data_s = (time.perf_counter() - tic) / (len(batches) * lc.batch_size)

    step_times = []
    for i, batch in enumerate(batches):
        tic = time.perf_counter()
        loss, _ = train_step(core, core, store, batch, batch["frame"].long(), params)
        trainer.optimizer.zero_grad()
        loss.backward()
        trainer.optimizer.step()
        if i:  # the first step warms up the allocator
            step_times.append(time.perf_counter() - tic)
    step_s = float(np.median(step_times)) / lc.batch_size
    per_window = data_s + step_s
    total = lc.epochs * lc.key_frames * lc.windows_per_frame
    print(
        f"threads {a.threads}, batch {lc.batch_size} windows of {cfg.patch.w}x{cfg.patch.w} "
        f"patches of {cfg.patch.m}x{cfg.patch.m}x{len(CHANNELS)}, D {cfg.model.dim}, "
        f"depth {cfg.model.depth}, queue {lc.queue}, encoder {cfg.model.encoder}"
    )
    print(f"data pipeline : {1 / data_s:8.1f} windows/s ({1e3 * data_s:.2f} ms a window)")
    print(
        f"train step    : {1 / step_s:8.1f} windows/s ({1e3 * step_s * lc.batch_size:.0f} ms "
        f"a step of {lc.batch_size})"
    )
    print(f"both          : {1 / per_window:8.1f} windows/s")
    print(
        f"projected     : {lc.epochs} epochs x {lc.key_frames} key frames x "
        f"{lc.windows_per_frame} windows = {total} windows -> {total * per_window / 60:.1f} min"
    )
    if a.epoch:  # one whole epoch of the real loop: sampler, loader, steps, store, logging
        tic = time.perf_counter()
        row = trainer.run_epoch(lc.epochs - 1)
        epoch_s = time.perf_counter() - tic
        print(
            f"one epoch     : {row['windows']:.0f} windows in {epoch_s:.1f} s "
            f"({row['windows_per_s']:.1f} windows/s) -> {lc.epochs} epochs "
            f"{lc.epochs * epoch_s / 60:.1f} min"
        )


if __name__ == "__main__":
    main()
