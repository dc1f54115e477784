"""The methods an experiment compares: one contract (:class:`Method`) and one registry.

A method is fitted on the training key frames (features and positive cells; ground truth only
for the supervised upper bounds), fixes its choices on the validation frames (``select``,
``experiment/select.py``), writes what it keeps once it has chosen (``finish``) and predicts a
level map for each test frame. The test route reaches ``predict`` only. :data:`REGISTRY` names
every method once: its id, the name tables and figures show, whether it is given ground truth,
and how it is made.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from terracld.config import TerraConfig
from terracld.experiment.inputs import FrameData
from terracld.experiment.method import Method
from terracld.experiment.select import best_on_validation, choice_record, distinct

# Candidates each method tries on the validation route after its configured value.
RISKY_FACTOR_CHOICES = (1.5, 2.0, 3.0, 4.0, 6.0)  # t₂ = factor · t₁ of the rule
GREY_CHOICES = ((0.3, 0.7), (0.2, 0.8), (0.1, 0.9), (0.4, 0.6), (0.5, 0.5))  # ORDAE (lo, hi)
ABSOLUTE_HEIGHTS_CHOICES = (True,)  # supervised trees with the absolute heights mu, mu_obs
PRIOR_ALPHA_CHOICES = (0.5, 1.0)  # α of the supervised network's prior correction


class RuleMethod(Method):
    name = "rule"

    def __init__(self, risky_factor: float, risky_factor_choices: Sequence[float] = ()) -> None:
        self.risky_factor = risky_factor
        self.choices = list(risky_factor_choices)
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.rule import fit_rule

        self.model = fit_rule(
            [f.features for f in frames],
            [f.positive for f in frames],
            frames[0].channels,
            risky_factor=self.risky_factor,
        )

    def predict(self, frame: FrameData) -> np.ndarray:
        return self.model.predict(frame.features, frame.channels)

    def select(self, frames: list[FrameData]) -> dict[str, Any]:
        """``rule_risky_factor`` (t₂ = factor · t₁) of best validation mIoU."""
        factors = distinct([self.risky_factor, *self.choices])
        t1 = self.model.t_traversable
        models = [replace(self.model, t_risky=f * t1) for f in factors]
        best, scores = best_on_validation(
            frames, [lambda fr, m=m: m.predict(fr.features, fr.channels) for m in models]
        )
        self.model, self.risky_factor = models[best], factors[best]
        return {"baselines.rule_risky_factor": choice_record(factors, scores, best)}


class OrdaeMethod(Method):
    name = "ordae"

    def __init__(
        self,
        grey: tuple[float, float],
        seed: int,
        window: int,  # cells of the local surface (baselines/ordae.py)
        grey_choices: Sequence[tuple[float, float]] = (),
    ) -> None:
        self.grey_choices = [tuple(g) for g in grey_choices]
        self.kwargs = {
            "lo": grey[0],
            "hi": grey[1],
            "seed": seed,
            "window": window,
        }
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.ordae import OrdaeSettings, fit_ordae

        self.model = fit_ordae(
            [f.features for f in frames],
            [f.positive for f in frames],
            frames[0].channels,
            OrdaeSettings(**self.kwargs),
        )

    def predict(self, frame: FrameData) -> np.ndarray:
        return self.model.predict(frame.features, frame.channels)

    def select(self, frames: list[FrameData]) -> dict[str, Any]:
        """The grey band ``ordae_grey`` of best validation mIoU (the net is not retrained)."""
        greys = distinct([(self.kwargs["lo"], self.kwargs["hi"]), *self.grey_choices])
        models = [replace(self.model, lo=lo, hi=hi) for lo, hi in greys]
        best, scores = best_on_validation(
            frames, [lambda fr, m=m: m.predict(fr.features, fr.channels) for m in models]
        )
        self.model = models[best]
        self.kwargs["lo"], self.kwargs["hi"] = greys[best]
        values = [list(g) for g in greys]
        return {"baselines.ordae_grey": choice_record(values, scores, best)}


class SupervisedMethod(Method):
    """The upper bound: fitted on the ground truth of the training frames (never the test's).

    One tree ensemble per candidate of ``absolute`` (whether the trees see the absolute heights
    mu, mu_obs; ``absolute`` first): with a validation route the one of best validation mIoU is
    kept, else the first."""

    name = "supervised"

    def __init__(
        self, seed: int, absolute: bool = False, absolute_choices: Sequence[bool] = ()
    ) -> None:
        self.seed = seed
        self.options = distinct([bool(absolute), *map(bool, absolute_choices)])
        self.models: list[Any] = []
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.supervised import ABSOLUTE_HEIGHTS, fit_supervised

        if any(f.levels is None for f in frames):
            raise ValueError("the supervised upper bound needs the training frames' ground truth")
        self.models = [
            fit_supervised(
                [f.features for f in frames],
                [f.levels for f in frames],
                seed=self.seed,
                channels=frames[0].channels,
                drop=() if absolute else ABSOLUTE_HEIGHTS,
            )
            for absolute in self.options
        ]
        self.model = self.models[0]

    def predict(self, frame: FrameData) -> np.ndarray:
        return self.model.predict(frame.features, frame.channels)

    def select(self, frames: list[FrameData]) -> dict[str, Any]:
        """With or without the absolute heights, of best validation mIoU."""
        best, scores = best_on_validation(
            frames, [lambda fr, m=m: m.predict(fr.features, fr.channels) for m in self.models]
        )
        self.model = self.models[best]
        return {"baselines.supervised_absolute_heights": choice_record(self.options, scores, best)}


class SupervisedNetMethod(Method):
    """The upper bound with our network (``baselines/supervised_net.py``): our encoder and
    classifier trained on the ground truth of the training frames (never the test's). Its
    prior correction α is the model's own, then ``alpha_choices`` on the validation route."""

    name = "supervised_net"

    def __init__(self, config: TerraConfig, alpha_choices: Sequence[float] = ()) -> None:
        self.config = config
        self.alpha_choices = list(alpha_choices)
        self.alphas: list[float] = []
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.supervised_net import fit_supervised_net

        if any(f.levels is None for f in frames):
            raise ValueError("the supervised network needs the training frames' ground truth")
        self.model = fit_supervised_net(
            [f.features for f in frames],
            [f.levels for f in frames],
            frames[0].channels,
            self.config,
        )
        self.alphas = distinct([self.model.alpha, *self.alpha_choices])

    def predict(self, frame: FrameData) -> np.ndarray:
        return self.model.predict(frame.features, frame.channels)

    def select(self, frames: list[FrameData]) -> dict[str, Any]:
        """The prior correction α of best validation mIoU (the net is not retrained)."""
        probs = {id(f): self.model.probabilities(f.features) for f in frames}
        best, scores = best_on_validation(
            frames,
            [
                lambda fr, a=a: self.model.levels(probs[id(fr)], fr.features, fr.channels, a)
                for a in self.alphas
            ],
        )
        self.model.alpha = self.alphas[best]
        return {"baselines.supervised_net_prior_alpha": choice_record(self.alphas, scores, best)}


@dataclass(frozen=True)
class MethodSpec:
    """One method of the registry."""

    id: str
    display: str  # its name in tables and figures
    uses_ground_truth: bool  # an upper bound, given the training frames' ground truth
    make: Callable[[TerraConfig, Path | None], Method]


def _rule(config: TerraConfig, work_dir: Path | None) -> Method:
    return RuleMethod(config.baselines.rule_risky_factor, RISKY_FACTOR_CHOICES)


def _ordae(config: TerraConfig, work_dir: Path | None) -> Method:
    from terracld.baselines.ordae import SURFACE_WINDOW, surface_window_cells

    b = config.baselines
    return OrdaeMethod(
        b.ordae_grey,
        config.learning.seed,
        surface_window_cells(SURFACE_WINDOW, config.grid.cell_size),
        GREY_CHOICES,
    )


def _supervised(config: TerraConfig, work_dir: Path | None) -> Method:
    return SupervisedMethod(config.learning.seed, absolute_choices=ABSOLUTE_HEIGHTS_CHOICES)


def _supervised_net(config: TerraConfig, work_dir: Path | None) -> Method:
    return SupervisedNetMethod(config, PRIOR_ALPHA_CHOICES)


def _cld(config: TerraConfig, work_dir: Path | None) -> Method:
    from terracld.experiment.cld import CldMethod

    if work_dir is None:
        raise ValueError("the cld method needs a work_dir for its training run")
    return CldMethod(config, work_dir)


# In the order tables list them: the baselines, ours, the upper bounds.
REGISTRY: dict[str, MethodSpec] = {
    spec.id: spec
    for spec in (
        MethodSpec("rule", "Rule-based", False, _rule),
        MethodSpec("ordae", "ORDAE-Net-style", False, _ordae),
        MethodSpec("cld", "Ours (CLD)", False, _cld),
        MethodSpec("supervised", "Supervised upper bound", True, _supervised),
        MethodSpec("supervised_net", "Supervised upper bound, our network", True, _supervised_net),
    )
}
METHOD_NAMES = tuple(REGISTRY)
GROUND_TRUTH_METHODS = tuple(k for k, spec in REGISTRY.items() if spec.uses_ground_truth)


def display_name(method: str) -> str:
    """The name tables and figures show for ``method`` (an id; other keys as they are)."""
    spec = REGISTRY.get(method)
    return method if spec is None else spec.display


def make_method(name: str, config: TerraConfig, work_dir: Path | None = None) -> Method:
    """The method called ``name`` with its parameters from the configuration; a method that
    trains keeps its run (checkpoints, logs) in ``work_dir``."""
    spec = REGISTRY.get(name)
    if spec is None:
        raise ValueError(f"unknown method {name!r} ({', '.join(METHOD_NAMES)})")
    return spec.make(config, work_dir)
