"""The per-cell student: shapes, zero padding, and a training loop that learns what it is shown."""

from __future__ import annotations

import numpy as np
import torch

from terracld.learning.distill import (
    DistillSet,
    DistillSettings,
    agreement,
    channel_scale,
    soft_cross_entropy,
    student_classes,
    train_student,
)
from terracld.learning.student_model import StudentPredictor, load_student, save_student
from terracld.model.student import CellStudent, StudentConfig


def test_one_prediction_per_cell_of_any_map_size():
    student = CellStudent(StudentConfig(in_channels=3, classes=4, width=4))
    for h, w in ((37, 37), (20, 64)):
        assert student(torch.zeros(2, 3, h, w)).shape == (2, 4, h, w)
    assert StudentConfig().receptive_field == 5 + 2 * (2 + 4 + 1)


def test_scaling_keeps_zero_padding_zero():
    student = CellStudent(StudentConfig(in_channels=2, classes=2, width=4, dilations=()))
    student.scale.copy_(torch.tensor([10.0, 0.5]))
    x = torch.zeros(1, 2, 9, 9)
    x[0, :, 4, 4] = 1.0
    # a zero map through scale-only input: every cell gives the same logits (bias only), so
    # the map's outside (zeros) reads like unobserved ground, as the teacher's padding
    flat = student(torch.zeros(1, 2, 9, 9))
    assert torch.allclose(flat, flat[..., :1, :1].expand_as(flat))
    assert not torch.allclose(student(x), flat)


def test_channel_scale_is_one_over_rms_of_known_cells():
    x = np.zeros((2, 4, 4), np.float32)
    x[0, :2] = 3.0  # rms 3 over the known cells (the first two rows)
    known = np.zeros((4, 4), bool)
    known[:2] = True
    np.testing.assert_allclose(channel_scale([x], [known]), [1 / 3.0, 1.0])


def test_soft_cross_entropy_counts_weighted_cells_only():
    logits = torch.zeros(1, 2, 1, 2)
    target = torch.tensor([[[[1.0, 0.0]], [[0.0, 1.0]]]])  # (1, 2, 1, 2)
    weight = torch.tensor([[[1.0, 0.0]]])
    assert torch.isclose(soft_cross_entropy(logits, target, weight), torch.log(torch.tensor(2.0)))


def rule_set(n_maps: int, seed: int) -> DistillSet:
    """Maps whose 'teacher' says class 1 where channel 0 exceeds 0.5 and the cell is known."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n_maps, 2, 24, 24, generator=g)
    cls = (x[:, 0] > 0.5).long()  # (N, 24, 24)
    target = torch.nn.functional.one_hot(cls, 2).permute(0, 3, 1, 2).to(torch.float16)
    return DistillSet(x, target, x[:, 1] > 0.2)


def test_the_student_learns_a_rule_it_can_express_and_keeps_its_best_epoch():
    torch.manual_seed(0)
    student = CellStudent(StudentConfig(in_channels=2, classes=2, width=8, dilations=(1,)))
    train, val = rule_set(8, 0), rule_set(4, 1)
    before = agreement(
        student_classes(student, val.features), val.teacher_classes(), val.known, [0, 2]
    )
    state, rows = train_student(
        student, train, val, DistillSettings(epochs=30, batch=4, lr=3e-2), levels=[0, 2]
    )
    best = max(r["val_level_agreement"] for r in rows)
    student.load_state_dict(state)
    after = agreement(
        student_classes(student, val.features), val.teacher_classes(), val.known, [0, 2]
    )
    assert after[1] == best >= 0.9 > before[1]
    assert rows[-1]["loss"] < rows[0]["loss"]


def test_a_saved_student_predicts_as_before_and_unknown_cells_stay_unknown(tmp_path):
    torch.manual_seed(0)
    student = CellStudent(StudentConfig(in_channels=3, classes=4, width=4))
    save_student(tmp_path / "s.pt", student, {"channels": ["a", "b", "c"]})
    back, meta = load_student(tmp_path / "s.pt")
    assert meta["channels"] == ["a", "b", "c"]
    x = np.random.default_rng(0).normal(size=(3, 30, 30)).astype(np.float32)
    known = np.ones((30, 30), bool)
    known[:5] = False
    cls, conf = StudentPredictor(back)(x, known)
    ref = student(torch.from_numpy(x)[None])[0].argmax(0).numpy()
    np.testing.assert_array_equal(cls[known], ref[known])
    assert (cls[~known] == 255).all() and (conf[~known] == 0).all() and (conf[known] > 0.25).all()
