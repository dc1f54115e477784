"""Schedules, evaluated per epoch e = 0 .. E−1 and passed into the step (MoCo style).

Learning rate (paper IV-C, "exponentially decayed"): ``lr(e) = lr₀ · γ^e``.

Pseudo-label momentum (paper IV-C, "decays polynomially after the initial 10 epochs"):

    m_l(e) = m_l₀                                         for e < e₀
    m_l(e) = m_end + (m_l₀ − m_end) · (1 − t)^p,  t = (e − e₀) / max(E − 1 − e₀, 1)

so m_l(e₀) = m_l₀ and m_l(E − 1) = m_end.

Key-encoder momentum, with ``horizon`` h > 0 and S steps in the run: ``min(m_θ, exp(−1 / (h ·
S)))``, so the key encoder keeps at most e^{−1/h} of its initialisation after the run.
"""

from __future__ import annotations

import math

LR_GAMMA = 0.95  # γ, the learning rate's decay per epoch
M_L_START = 0.99  # m_l₀, the pseudo labels' initial momentum (the paper's)
M_L_DECAY_START = 10  # e₀, the epochs m_l stays at m_l₀ (the paper's)
M_L_END = 0.8  # m_end, m_l at the last epoch (PiCO's end value)
M_L_POWER = 2.0  # p, the exponent of the m_l decay
M_THETA = 0.999  # m_θ, the key encoder's momentum (the paper's)
M_THETA_HORIZON = 0.05  # h of the key-encoder momentum


def lr_at(epoch: int, lr0: float, gamma: float = LR_GAMMA) -> float:
    return lr0 * gamma**epoch


def m_l_at(
    epoch: int, m_l0: float, decay_start: int, epochs: int, m_end: float, power: float
) -> float:
    if epoch < decay_start:
        return m_l0
    t = min((epoch - decay_start) / max(epochs - 1 - decay_start, 1), 1.0)
    return m_end + (m_l0 - m_end) * (1.0 - t) ** power


def key_momentum(m_theta: float, horizon: float, total_steps: int) -> float:
    if horizon <= 0:
        return m_theta
    return min(m_theta, math.exp(-1.0 / (horizon * max(total_steps, 1))))
