"""Schedules, evaluated per epoch e = 0 .. E−1 and passed into the step (MoCo style).

Learning rate (paper IV-C, "exponentially decayed"): ``lr(e) = lr₀ · γ^e``.

Pseudo-label momentum (paper IV-C: m_l = 0.99, "decays polynomially after the initial 10
epochs"; the end value and exponent are ours, PiCO ends its range at 0.8):

    m_l(e) = m_l₀                                         for e < e₀ (m_l_decay_start)
    m_l(e) = m_end + (m_l₀ − m_end) · (1 − t)^p,  t = (e − e₀) / max(E − 1 − e₀, 1)

so m_l(e₀) = m_l₀ and m_l(E − 1) = m_end; a lower momentum later lets y_n follow the
prototypes faster once the embedding has settled.

Key-encoder momentum, sized to the run (issue 12 (a)): after S steps at momentum m the key
encoder keeps m^S of its random initialisation; MoCo's and PiCO's 0.999 assume 10⁵ steps.
With ``horizon`` h > 0 the momentum is ``min(m_θ, exp(−1 / (h · S)))``: the key encoder's
memory is at most h · S steps, and after the run m^S ≤ e^{−1/h} (e^{−20} at h = 0.05).
"""

from __future__ import annotations

import math


def lr_at(epoch: int, lr0: float, gamma: float) -> float:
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
