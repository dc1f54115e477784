"""Where the prototypes' first partition comes from: the seed sample (``trainer.SEED_WINDOWS``)
of the token k-means."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tests.test_learning_state import Unit, step_params

from terracld.learning.pico import LabelDisambiguation
from terracld.learning.step import seed_from_batches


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
PARAMS = step_params()


def mean_query(m: LabelDisambiguation, tokens: torch.Tensor) -> torch.Tensor:
    """The normalised mean query of ``tokens``: ψ_c of a token cluster holding exactly them."""
    return F.normalize(m(tokens)[0].detach().sum(dim=0), dim=0)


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
    # from both windows the rare group is a class of its own: its prototype is the mean query
    # of the six rare tokens alone, and its share theirs among the ambiguous tokens
    own = F.cosine_similarity(both.prototypes, mean_query(both, rare)[None])
    c = int(own.argmax())
    assert c != 0 and float(own[c]) > 1 - 1e-5
    assert abs(float(both.class_prior[c]) - 6 / 120) < 0.02
    # from the first window alone no class is theirs
    alone = F.cosine_similarity(one.prototypes, mean_query(one, rare)[None])
    assert float(alone.max()) < 1 - 1e-3
    assert not bool(torch.equal(one.prototypes, both.prototypes))


def test_trainer_seeds_from_seed_windows_before_the_epochs_first_step(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tiny_schedule: None
) -> None:
    from tests.test_learning_resume import TINY, tiny_frames

    from terracld.config import load_config
    from terracld.labels.dataset import make_window_dataset
    from terracld.learning import trainer as trainer_module
    from terracld.learning.build import learner_args, make_learner, make_store
    from terracld.learning.trainer import Trainer

    seen: list[int] = []
    real = LabelDisambiguation.seed_prototypes_by_token_kmeans

    def spy(self, z, tokens, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(len(z))
        return real(self, z, tokens, *args, **kwargs)

    monkeypatch.setattr(LabelDisambiguation, "seed_prototypes_by_token_kmeans", spy)

    def tokens_seen(windows: int) -> tuple[int, list[int]]:
        """Tokens the seeding saw, and the valid tokens of each batch of the seed epoch."""
        monkeypatch.setattr(trainer_module, "SEED_WINDOWS", windows)
        cfg = load_config(overrides=[*TINY, "learning.epochs=2"])
        features, positives = tiny_frames()
        data = make_window_dataset(features, positives, ("a", "b", "c", "observed"), cfg)
        torch.manual_seed(0)
        core = make_learner(**learner_args(cfg, in_channels=4))
        store = make_store(np.stack(positives), cfg.learning.k)
        out = tmp_path / str(windows)
        trainer = Trainer(core, store, data, cfg.learning, cfg.patch.m, torch.device("cpu"), out)
        seen.clear()
        trainer.run()
        assert bool(core.prototypes_seeded) and len(seen) == 1  # once, at the seed epoch
        return seen[0], [int(b["valid"].sum()) for b in trainer._loader(1)]

    seen_first, batches = tokens_seen(3)
    assert seen_first == batches[0]  # the seed epoch's first batch (batch_size 3)
    seen_all, batches = tokens_seen(6)
    assert len(batches) == 2 and seen_all == sum(batches)  # all six windows (3 frames × 2)
