"""Where the prototypes' first partition comes from: the seed sample (``learning.seed_windows``),
the centre weighting of the token k-means and the token partition kept in the learner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tests.test_learning_state import Unit

from terracld.learning.pico import LabelDisambiguation, centre_weights
from terracld.learning.pseudo_labels import PseudoLabelStore
from terracld.learning.step import StepParams, seed_from_batches, train_step


def learner(k: int = 3, f: int = 5, d: int = 4) -> LabelDisambiguation:
    torch.manual_seed(0)
    return LabelDisambiguation(Unit(f, d), dim=d, k=k, queue_size=64)


def batch(tokens: torch.Tensor, positive: int = 0, k: int = 3) -> dict[str, torch.Tensor]:
    """One window of ``tokens: (T, F)`` in the layout of the window dataset (identity tokenize);
    its first ``positive`` tokens are positives (candidate set {0})."""
    t = len(tokens)
    cand = torch.ones(1, t, k)
    cand[0, :positive] = torch.tensor([1.0] + [0.0] * (k - 1))
    return {
        "views": torch.stack([tokens, tokens])[None],  # (1, 2, T, F)
        "token_index": torch.arange(t).expand(1, 2, t),
        "valid": torch.ones(1, t, dtype=torch.bool),
        "candidates": cand,
        "centres": torch.stack([torch.arange(t), torch.zeros(t, dtype=torch.long)], dim=1)[None],
    }


def ground(n: int, look: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = 0.1 * torch.randn(n, 5, generator=g)
    x[:, 0] += look
    return x


ID = lambda v: v  # noqa: E731  (the windows are tokens already)
PARAMS = StepParams(0.99, 0.99, 0.99, 0.1, 0.5, "sum", patch=1, seeding="kmeans_tokens")


def test_seeding_from_several_batches_finds_what_one_batch_lacks() -> None:
    # the first window is ground of two looks; the rare tall group appears in the second only
    first = torch.cat([ground(40, 0.0, 1), ground(60, 2.0, 2)])
    rare = torch.full((6, 5), 4.0) + 0.1 * torch.randn(
        6, 5, generator=torch.Generator().manual_seed(3)
    )
    second = torch.cat([ground(40, 0.0, 4), ground(54, 2.0, 5), rare])
    one, both = learner(), learner()
    assert seed_from_batches(one, [batch(first, positive=40)], PARAMS, tokenize=ID) == 100
    assert (
        seed_from_batches(both, [batch(first, 40), batch(second, 40)], PARAMS, tokenize=ID) == 200
    )
    anywhere = torch.ones(6, 3)
    rare_one = one.token_labels(rare, anywhere)
    rare_both = both.token_labels(rare, anywhere)
    look_both = both.token_labels(ground(50, 2.0, 6), torch.ones(50, 3))
    # from both windows the rare group is a class of its own, apart from both ground looks
    assert len(set(rare_both.tolist())) == 1
    assert int(rare_both[0]) not in (0, *look_both.tolist())
    assert abs(float(both.class_prior[rare_both[0]]) - 6 / 120) < 0.02
    # from the first window alone it is not: it falls in a class of the second ground look
    look_one = one.token_labels(ground(50, 2.0, 6), torch.ones(50, 3))
    assert set(rare_one.tolist()) <= set(look_one.tolist())
    assert not bool(torch.equal(one.prototypes, both.prototypes))


def test_trainer_seeds_from_seed_windows_before_the_epochs_first_step(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.test_learning_resume import TINY, tiny_frames

    from terracld.config import load_config
    from terracld.labels.dataset import make_window_dataset
    from terracld.learning.build import learner_args, make_learner, make_store
    from terracld.learning.trainer import Trainer, settings_from_config

    seen: list[int] = []
    real = LabelDisambiguation.seed_prototypes_by_token_kmeans

    def spy(self, z, tokens, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(len(z))
        return real(self, z, tokens, *args, **kwargs)

    monkeypatch.setattr(LabelDisambiguation, "seed_prototypes_by_token_kmeans", spy)

    def tokens_seen(windows: int) -> int:
        cfg = load_config(
            overrides=[
                *TINY,
                "learning.epochs=2",
                "learning.prototype_seeding=kmeans_tokens",
                f"learning.seed_windows={windows}",
            ]
        )
        features, positives = tiny_frames()
        data = make_window_dataset(features, positives, ("a", "b", "c", "observed"), cfg)
        torch.manual_seed(0)
        core = make_learner(**learner_args(cfg, in_channels=4))
        store = make_store(np.stack(positives), cfg.learning.k)
        settings = settings_from_config(cfg.learning, cfg.patch)
        trainer = Trainer(core, store, data, settings, torch.device("cpu"), tmp_path / str(windows))
        seen.clear()
        trainer.run()
        assert bool(core.prototypes_seeded) and len(seen) == 1  # once, at the seed epoch
        assert core.has_token_partition
        return seen[0]

    per_window = 16  # patch.w = 4: 4 × 4 tokens a window, every centre observed
    assert tokens_seen(0) == 3 * per_window  # the seed epoch's first batch (batch_size 3)
    assert tokens_seen(6) == 6 * per_window  # all six windows of the epoch (3 frames × 2)


def test_centre_weights_weigh_each_cell_by_its_distance_from_the_centre() -> None:
    w = centre_weights(2 * 9, 3, sigma=1.0)  # two channels of 3 × 3 cells
    assert w.shape == (18,)
    grid = w[:9].reshape(3, 3) ** 2  # the weight of a squared difference
    assert float(grid[1, 1]) == 1.0
    assert torch.isclose(grid[0, 1], torch.tensor(torch.e**-0.5, dtype=grid.dtype))
    assert torch.isclose(grid[0, 0], torch.tensor(torch.e**-1.0, dtype=grid.dtype))
    assert torch.equal(w[:9], w[9:])
    # in the k-means space a patch that differs at its centre is farther than one that
    # differs as much at a corner
    m = learner(f=9)
    m.token_weights = centre_weights(9, 3, sigma=1.0)
    base = torch.zeros(1, 9)
    centre, corner = base.clone(), base.clone()
    centre[0, 4], corner[0, 0] = 1.0, 1.0
    space = m.token_space
    assert float((space(centre) - space(base)).norm()) > float((space(corner) - space(base)).norm())


def test_the_token_partition_is_saved_with_the_learner_and_old_models_load() -> None:
    m = learner()
    tokens = torch.cat([ground(30, 0.0, 1), ground(30, 2.0, 2), ground(30, 4.0, 3)])
    z = m(tokens)[0].detach()
    m.seed_prototypes_by_token_kmeans(z, tokens, torch.ones(90, 3), torch.Generator())
    assert m.token_centres.shape == (3, 5) and m.token_weights.shape == (5,)
    again = learner()
    again.load_state_dict(m.state_dict())
    assert torch.equal(again.token_centres, m.token_centres)
    assert torch.equal(
        again.token_labels(tokens, torch.ones(90, 3)), m.token_labels(tokens, torch.ones(90, 3))
    )
    old = {k: v for k, v in m.state_dict().items() if not k.startswith("token_")}
    before = learner()
    before.load_state_dict(old)  # a model written before the partition was kept
    assert not before.has_token_partition


def test_an_anchored_warm_up_labels_tokens_by_the_token_partition() -> None:
    # identical prototypes give every token one prototype label; the token partition does not
    tokens = torch.cat([ground(20, 0.0, 1), ground(20, 3.0, 2)])
    queues = {}
    for anchor in (False, True):
        m = learner(k=2)
        b = batch(tokens, positive=0, k=2)
        z = m(tokens)[0].detach()
        m.seed_prototypes_by_token_kmeans(z, tokens, torch.ones(40, 2), torch.Generator())
        m.prototypes.copy_(F.normalize(torch.ones(2, 4), dim=1))  # no longer tell them apart
        store = PseudoLabelStore(torch.ones(1, 40, 40, 2))
        p = StepParams(
            0.99,
            0.99,
            0.99,
            0.1,
            0.5,
            "sum",
            patch=1,
            warmup=True,
            seeding="kmeans_tokens",
            anchor=anchor,
        )
        train_step(m, m, store, b, torch.zeros(1, dtype=torch.long), p, tokenize=lambda v: v)
        queues[anchor] = m.queue_labels[:40].clone()
    assert len(set(queues[False].tolist())) == 1
    anchored = queues[True]
    assert len(set(anchored[:20].tolist())) == 1 and len(set(anchored[20:].tolist())) == 1
    assert int(anchored[0]) != int(anchored[20])
