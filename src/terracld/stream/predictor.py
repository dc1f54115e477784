"""Streaming prediction, as on the vehicle: one scan in, one traversability map out.

:class:`StreamPredictor` holds the terrain model and the trained learner. Each
:meth:`~StreamPredictor.step` fuses a scan with its pose, builds F_t around the vehicle's
ground point and classifies it with :func:`~terracld.learning.predictor.predict_frame`, as
``terracld build-maps`` + ``terracld predict`` do. With a student (``stream.predictor``) one
pass of the student over F_t replaces the LW-Transformer's tiling. No file I/O here: the
command (``terracld.cli.stream``) reads, writes and adds the ``read`` and ``write`` timings.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from terracld.errors import ConfigError, InputError
from terracld.learning.model_file import ModelRecord
from terracld.learning.predictor import Predictor
from terracld.mapping.features import observed_mask
from terracld.mapping.feed import TerrainFeed
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import FeatureMap, TerrainModel

if TYPE_CHECKING:
    from terracld.config import TerraConfig

STAGES = ("read", "fuse", "features", "predict", "write")  # in the order a frame passes them


@dataclass
class StreamResult:
    """The map of one frame, on the local grid of its F_t."""

    frame: int
    grid: LocalGrid
    cls: np.ndarray  # (n, n) uint8, 255 unknown
    level: np.ndarray  # (n, n) uint8 Level codes, 255 unknown
    confidence: np.ndarray  # (n, n) float32 in [0, 1], 0 unknown
    pose: np.ndarray  # (4, 4) float64 LiDAR pose, sensor -> world
    timings: dict[str, float] = field(default_factory=dict)  # ms per stage
    fmap: FeatureMap | None = None  # F_t the map was predicted from (for the bag's grid_map)
    source: str = ""  # what classified it, when that changes during a drive (stream --learn)


def _ms(tic: float) -> float:
    return (time.perf_counter() - tic) * 1e3


def timed_fuse(feed: TerrainFeed, frame: Any) -> tuple[np.ndarray, float]:
    """Add the scan of ``frame`` to ``feed``'s terrain model; its pose and the time (ms)."""
    tic = time.perf_counter()
    pose = feed.fuse(frame)
    return pose, _ms(tic)


class MapStream(Protocol):
    """What ``stream/session.py`` steps through a drive: scans in, maps out."""

    feed: TerrainFeed
    levels: list[int]  # the class table of the maps (empty before a learner's first model)
    t_body_lidar: np.ndarray  # (4, 4) T_BL

    @property
    def description(self) -> str: ...

    def fuse(self, frame: Any) -> tuple[np.ndarray, float]: ...

    def step(self, frame: Any) -> StreamResult: ...

    def summary(self) -> dict[str, Any] | None: ...

    def warm_up(self) -> None:
        """Every stage once on a synthetic scan, the drive's state left as it is."""

    def finish(self) -> None:
        """The drive has ended (however it ended)."""


class StreamPredictor:
    """Terrain model + learner; ``step(frame)`` per scan, in the order of the drive."""

    def __init__(
        self,
        terrain: TerrainModel,
        predictor: Predictor,  # its configuration: patch.dense_stride, learning.predict_*
        t_body_lidar: np.ndarray,  # (4, 4) T_BL, the LiDAR's pose in the body frame
        cells: str = "elevation",  # "elevation": every cell with an elevation; "observed"
        has_poses: bool = True,
        student: Classifier | None = None,  # replaces the teacher's tiling when given
    ) -> None:
        self.feed = TerrainFeed(terrain, t_body_lidar, has_poses)
        self.predictor = predictor
        self.levels = predictor.levels
        self.t_body_lidar = t_body_lidar
        self.cells = cells
        self.student = student

    @property
    def terrain(self) -> TerrainModel:
        """The terrain model the scans are fused into."""
        return self.feed.model

    @property
    def description(self) -> str:
        """Who classifies the cells, in words (the latency table's title)."""
        if self.student is not None:
            dtype = str(getattr(self.student, "dtype", "")).replace("torch.", "")
            return f"student ({dtype}), every cell"
        return f"teacher, dense stride {self.predictor.stride}"

    def fuse(self, frame: Any) -> tuple[np.ndarray, float]:
        """Add the scan of ``frame`` to the terrain model; its pose and the time taken (ms)."""
        return timed_fuse(self.feed, frame)

    def summary(self) -> dict[str, Any] | None:
        """Nothing beyond the latencies: the model stays the same through the drive."""
        return None

    def finish(self) -> None:
        """Nothing to end: the model stays the same through the drive."""

    def warm_up(self) -> None:
        """Every stage once on the feed's rehearsal (``TerrainFeed.rehearse``), state kept."""
        fmap = self.feed.rehearse()
        self.classify(fmap.features.astype(np.float32, copy=False), fmap.channels)

    def step(self, frame: Any) -> StreamResult:
        """Fuse ``frame``'s scan, build F_t, predict: the map of this frame."""
        pose, fuse_ms = self.fuse(frame)
        tic = time.perf_counter()
        fmap = self.feed.feature_map(pose)
        features = fmap.features.astype(np.float32, copy=False)  # (C, n, n)
        features_ms = _ms(tic)
        tic = time.perf_counter()
        cls, level, conf = self.classify(features, fmap.channels)
        predict_ms = _ms(tic)
        return StreamResult(
            frame=frame.index,
            grid=fmap.grid,
            cls=cls,
            level=level,
            confidence=conf,
            pose=pose,
            timings={"fuse": fuse_ms, "features": features_ms, "predict": predict_ms},
            fmap=fmap,
        )

    def classify(
        self, features: np.ndarray, channels: Sequence[str]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``features: (C, n, n)`` float32 of F_t -> class, level and confidence, each (n, n)."""
        from terracld.mapping.cost import valid_cells

        if self.cells == "elevation":  # every cell with a measured or BGK elevation, as cld
            known = valid_cells(features, channels)
        else:  # the observed cells, as `terracld predict`
            known = observed_mask(features)
        if self.student is not None:
            cls, conf = self.student(features, known)
        else:
            cls, conf = self.predictor.classes(features, known)
        return cls, self.predictor.level_map(cls, features), conf


Classifier = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``(features (C, n, n), known (n, n)) -> (class, confidence)``, e.g. a StudentPredictor."""


def trained_terrain_kind(model_path: Path) -> str | None:
    """The terrain kind of the run that wrote ``model_path`` (its ``config.yaml``), if known."""
    from terracld.learning.model_settings import run_config

    tree = run_config(model_path) or {}
    return (tree.get("terrain") or {}).get("kind")


def make_stream(cfg: TerraConfig, model_path: Path, has_poses: bool = True) -> StreamPredictor:
    """The predictor of ``cfg`` with the learner of ``model_path``; :class:`InputError` when
    the terrain model or its channels differ from the learner's training."""
    from terracld.learning.model_file import load_model
    from terracld.learning.model_policy import policy_for
    from terracld.mapping.feed import terrain_kwargs
    from terracld.mapping.models import make_terrain_model

    core, record = load_model(model_path)
    record = policy_for(record, cfg, model_path)
    kind = cfg.terrain.kind
    trained = trained_terrain_kind(model_path)
    if trained is not None and trained != kind:
        raise InputError(
            model_path, f"was trained on terrain.kind={trained}, the stream uses {kind}"
        )
    terrain = make_terrain_model(kind, **terrain_kwargs(cfg))
    if list(terrain.channels) != list(record.channels):
        raise InputError(
            model_path,
            f"channels {list(record.channels)} differ from terrain.kind={kind}'s "
            f"{list(terrain.channels)}",
        )
    stride = cfg.stream.dense_stride
    if stride is not None and not 1 <= stride <= record.patch:
        raise ConfigError(f"stream.dense_stride must lie in [1, M={record.patch}], got {stride}")
    return StreamPredictor(
        terrain,
        Predictor(core, record, cfg, stride),
        cfg.vehicle.body_to_lidar(),
        cfg.stream.cells,
        has_poses,
        student_for(cfg, model_path, record),
    )


def student_path(cfg: TerraConfig, model_path: Path) -> Path:
    """``stream.student``, else ``student.pt`` beside ``model.pt``."""
    from terracld.learning.student_model import STUDENT_FILE

    return Path(cfg.stream.student) if cfg.stream.student else model_path.parent / STUDENT_FILE


def student_for(cfg: TerraConfig, model_path: Path, model: ModelRecord) -> Classifier | None:
    """The student ``stream.predictor`` asks for (``auto``: when its file exists), or None.

    Raises :class:`InputError` when the student was distilled from other channels or classes.
    """
    from terracld.learning.student_model import STUDENT_DTYPE

    path = student_path(cfg, model_path)
    choice = cfg.stream.predictor
    if choice == "teacher" or (choice == "auto" and not path.is_file()):
        return None
    return checked_student(path, model, STUDENT_DTYPE)


def checked_student(path: Path, model: ModelRecord, dtype: str) -> Classifier:
    """The student of ``path`` for ``model``, predicting in ``dtype`` (``STUDENT_DTYPE``).

    Raises :class:`InputError` when the student was distilled from other channels or classes.
    """
    from terracld.learning.student_model import StudentPredictor, load_student, resolve_dtype

    student, record = load_student(path)
    if list(record.get("channels", [])) != list(model.channels):
        raise InputError(path, f"was distilled on channels {record.get('channels')}, "
                         f"the model has {list(model.channels)}")  # fmt: skip
    if student.cfg.classes != model.k:
        raise InputError(path, f"has {student.cfg.classes} classes, the model {model.k}")
    return StudentPredictor(student, resolve_dtype(dtype))
