"""The methods an experiment compares, behind one small interface.

A method is fitted on the training key frames (features and positive cells; ground truth only
for the supervised upper bounds) and predicts a level map for each test frame. It may have
``select(frames) -> choices``, fixing its choices on the validation frames
(``experiment/select.py``). The test route reaches ``predict`` only.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from terracld.config import TerraConfig
from terracld.experiment.inputs import FrameData
from terracld.experiment.select import best_on_validation, choice_record, distinct


class Method(Protocol):
    name: str

    def fit(self, frames: list[FrameData]) -> None: ...

    def predict(self, frame: FrameData) -> np.ndarray:
        """Level map ``(n, n)`` uint8 (``terracld.data.ontology.Level`` codes)."""
        ...


class RuleMethod:
    name = "rule"

    def __init__(
        self, quantile: float, risky_factor: float, risky_factor_choices: list[float] = ()
    ) -> None:
        self.quantile, self.risky_factor = quantile, risky_factor
        self.choices = list(risky_factor_choices)
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.rule import fit_rule

        self.model = fit_rule(
            [f.features for f in frames],
            [f.positive for f in frames],
            frames[0].channels,
            self.quantile,
            self.risky_factor,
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


class OrdaeMethod:
    name = "ordae"

    def __init__(
        self,
        obstacle_height: float,
        epochs: int,
        lr: float,
        grey: tuple[float, float],
        seed: int,
        grey_choices: list[tuple[float, float]] = (),
        window: int | None = None,
    ) -> None:
        self.grey_choices = [tuple(g) for g in grey_choices]
        self.kwargs = {
            "obstacle_height": obstacle_height,
            "epochs": epochs,
            "lr": lr,
            "lo": grey[0],
            "hi": grey[1],
            "seed": seed,
            "window": window,
        }
        self.model = None

    def fit(self, frames: list[FrameData]) -> None:
        from terracld.baselines.ordae import fit_ordae

        self.model = fit_ordae(
            [f.features for f in frames],
            [f.positive for f in frames],
            frames[0].channels,
            **self.kwargs,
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


class SupervisedMethod:
    """The upper bound: fitted on the ground truth of the training frames (never the test's).

    One tree ensemble per candidate of ``baselines.supervised_absolute_heights`` (the
    configured value first): with a validation route the one of best validation mIoU is kept,
    else the configured one.
    """

    name = "supervised"

    def __init__(
        self, max_cells: int, seed: int, absolute: bool = False, absolute_choices: list = ()
    ) -> None:
        self.max_cells, self.seed = max_cells, seed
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
                max_cells=self.max_cells,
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


class SupervisedNetMethod:
    """The upper bound with our network (``baselines/supervised_net.py``): our encoder and
    classifier trained on the ground truth of the training frames (never the test's)."""

    name = "supervised_net"

    def __init__(self, config: TerraConfig) -> None:
        self.config = config
        b = config.baselines
        self.alphas = distinct(
            [b.supervised_net_prior_alpha, *b.supervised_net_prior_alpha_choices]
        )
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
        self.model.alpha = self.alphas[0]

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


# Every method, and those that are given the training frames' ground truth (upper bounds).
METHOD_NAMES = ("cld", "rule", "ordae", "supervised", "supervised_net")
GROUND_TRUTH_METHODS = ("supervised", "supervised_net")


def make_method(name: str, config: TerraConfig, work_dir: Path | None = None) -> Method:
    """The method called ``name`` with its parameters from the configuration.

    ``work_dir`` is where a method that trains keeps its run (checkpoints, logs).
    """
    b = config.baselines
    if name == "rule":
        return RuleMethod(b.rule_quantile, b.rule_risky_factor, b.rule_risky_factor_choices)
    if name == "ordae":
        from terracld.baselines.ordae import surface_window_cells

        return OrdaeMethod(
            b.ordae_obstacle_height,
            b.ordae_epochs,
            b.ordae_lr,
            b.ordae_grey,
            config.learning.seed,
            b.ordae_grey_choices,
            None
            if b.ordae_heights == "absolute"
            else surface_window_cells(b.ordae_surface_window, config.grid.cell_size),
        )
    if name == "supervised":
        return SupervisedMethod(
            b.supervised_max_cells,
            config.learning.seed,
            b.supervised_absolute_heights,
            b.supervised_absolute_heights_choices,
        )
    if name == "supervised_net":
        return SupervisedNetMethod(config)
    if name == "cld":
        from terracld.experiment.cld import CldMethod

        if work_dir is None:
            raise ValueError("the cld method needs a work_dir for its training run")
        return CldMethod(config, work_dir)
    raise ValueError(f"unknown method {name!r} ({', '.join(METHOD_NAMES)})")
