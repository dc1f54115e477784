"""The paper's figures on RELLIS-3D (Xue et al., Tables I and II), printed beside ours.

They are the paper's RELLIS-3D sequences 01 (training) and 04 (test); beside ours they compare
orderings, not values.
"""

from __future__ import annotations

# Table I: ablations. Key: (input, encoder, loss) -> (PA, mIoU).
TABLE_I: dict[tuple[str, str, str], tuple[float, float]] = {
    ("s_bev", "lw_transformer", "sum"): (0.6477, 0.3816),
    ("m_bev", "lw_transformer", "sum"): (0.8679, 0.6469),
    ("full", "resnet18", "sum"): (0.7939, 0.5785),
    ("full", "alexnet", "sum"): (0.8161, 0.6071),
    ("full", "lw_transformer", "cont"): (0.7371, 0.5428),
    ("full", "lw_transformer", "cls"): (0.6861, 0.4531),
    ("full", "lw_transformer", "sum"): (0.8951, 0.6759),
}

# Table II: methods -> (PA, mIoU).
TABLE_II: dict[str, tuple[float, float]] = {
    "rule": (0.8239, 0.5382),
    "ordae": (0.5053, 0.3279),
    "cld": (0.8951, 0.6759),
}

INPUT_NAMES = {"s_bev": "S-BEV", "m_bev": "M-BEV", "full": "F"}
ENCODER_NAMES = {"lw_transformer": "LW-Transformer", "resnet18": "ResNet-18", "alexnet": "AlexNet"}
LOSS_NAMES = {"sum": "L_sum", "cont": "L_cont", "cls": "L_cls"}
