"""Typed, nested configuration with the paper's values as defaults.

One :class:`TerraConfig` holds every parameter of the pipeline. It is built from defaults, then
a YAML file (``--config FILE``), then command-line overrides (``--set section.key=value``), and
validated once; the resolved result is written into every output folder (``config.yaml``).

Components never see this object: factories read it and pass plain keyword arguments. The
training loop (``learning/trainer.py``) and its step read the ``learning`` section itself.
Units are in the field comments: metres (m), radians (rad), frames, seconds (s).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from terracld.errors import ConfigError
from terracld.io import atomic_write_text
from terracld.validators import (
    CountInt,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
)

log = logging.getLogger("terracld.config")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class RosConfig(_Section):
    """Topics and frames of ROS 1 / ROS 2 bags and MCAP files (data/rosbag.py)."""

    scan_topic: str | None = None  # sensor_msgs/PointCloud2; None: the only such topic
    pose_topic: str | None = None  # nav_msgs/Odometry; None: the only such topic
    pose_source: Literal["odometry", "tf"] = "odometry"
    tf_parent: str = "odom"  # with pose_source tf: the transform tf_parent -> tf_child
    tf_child: str = "base_link"
    pose_frame: Literal["body", "lidar"] = "body"  # whose pose the messages give


class DataConfig(_Section):
    # dataset layout (data/): auto detects rellis3d, semantickitti or rosbag from the path
    reader: Literal["auto", "rellis3d", "semantickitti", "rosbag"] = "auto"
    ontology: str | None = None  # id -> name table; None: the reader's own
    # level the poses to the mean up vector (data/level.py); auto: if tilted past the tolerance
    level_world: Literal["auto", "always", "never"] = "auto"
    ros: RosConfig = Field(default_factory=RosConfig)


class GridConfig(_Section):
    """The local map F_t around the vehicle (gravity-aligned, axes along the world's x, y)."""

    cell_size: PositiveFloat = 0.2  # m, side of a square cell
    size: PositiveFloat = 40.0  # m, side of the square map centred on the vehicle

    @model_validator(mode="after")
    def _whole_cells(self) -> GridConfig:
        n = self.size / self.cell_size
        if abs(n - round(n)) > 1e-6:
            raise ValueError(
                f"map size {self.size} m is not a whole number of {self.cell_size} m cells"
            )
        return self

    @property
    def n_cells(self) -> int:
        """Cells along each side of the map (200 by default)."""
        return round(self.size / self.cell_size)


class VehicleConfig(_Section):
    """The platform: wheel contacts in the body frame {B} and the LiDAR's mounting.

    {B} has x forward, y left, z up, its origin on the ground between the four wheel contacts.
    Defaults are close to a Clearpath Warthog, the RELLIS-3D platform.
    """

    length: PositiveFloat = 1.52  # m, body footprint along x
    width: PositiveFloat = 1.38  # m, body footprint along y
    wheelbase: PositiveFloat = 1.1  # m, front to rear axle
    track: PositiveFloat = 1.2  # m, left to right wheel contact
    # four contact points [[x, y], ...] in {B} (lf, rf, lr, rr); None: from wheelbase, track
    contacts: list[list[float]] | None = None
    lidar_xyz: tuple[float, float, float] = (0.0, 0.0, 1.4)  # m, LiDAR origin in {B}
    lidar_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad, LiDAR orientation in {B}
    max_step: float = 0.25  # m, the tallest rigid step the platform climbs
    max_brush_height: PositiveFloat = 2.0  # m, the tallest vegetation it may enter with care
    max_slope: float = 0.35  # rad, the steepest slope it drives

    @field_validator("contacts")
    @classmethod
    def _four_points(cls, value: list[list[float]] | None) -> list[list[float]] | None:
        if value is not None and (len(value) != 4 or any(len(p) != 2 for p in value)):
            raise ValueError("contacts must be four [x, y] points (lf, rf, lr, rr)")
        return value

    def body_to_lidar(self) -> np.ndarray:
        """T_BL ``(4, 4)``: the LiDAR's pose in {B} (rotation R = Rz(yaw) Ry(pitch) Rx(roll))."""
        from scipy.spatial.transform import Rotation

        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_euler("xyz", self.lidar_rpy).as_matrix()
        pose[:3, 3] = self.lidar_xyz
        return pose

    def contact_points(self) -> list[tuple[float, float]]:
        """Wheel contacts in {B}, ordered left-front, right-front, left-rear, right-rear."""
        if self.contacts is not None:
            return [(float(x), float(y)) for x, y in self.contacts]
        hx, hy = self.wheelbase / 2, self.track / 2
        return [(hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)]


class TerrainConfig(_Section):
    """Spatial-temporal terrain model (paper III-A); equations in terracld.mapping.bgk."""

    kind: Literal["full", "s_bev", "m_bev"] = "full"  # F (fusion + BGK), S-BEV or M-BEV inputs
    keep_radius: PositiveFloat = 60.0  # m, fused cells farther from the vehicle are evicted
    min_range: NonNegativeFloat = 1.0  # m, nearer points (the vehicle itself) are not fused
    max_range: PositiveFloat = 40.0  # m, points farther from the sensor are not fused
    m_bev_scans: CountInt = 10  # scans put together for M-BEV, the current one included
    compress_maps: bool = False  # deflate F_t files (deflate level 1)

    @model_validator(mode="after")
    def _ranges(self) -> TerrainConfig:
        if self.min_range >= self.max_range:
            raise ValueError(f"min_range {self.min_range} m must be below max_range")
        return self


class LabelConfig(_Section):
    """Automated labels from the wheels' tracks (paper III-B)."""

    past_frames: NonNegativeInt = 300  # frames before t whose contacts label F_t (t_p = t - this)
    future_frames: NonNegativeInt = 300  # frames after t (t_f = t + this); offline labelling
    # the poses poses.txt records past the last scan (the vehicle's later path) label the
    # cells they cross in the terrain model of the scans there are
    after_last_scan: bool = True


class PatchConfig(_Section):
    """Patches of M×M cells, windows of W×W patches (paper III-B, III-C)."""

    m: int = 11  # cells along a patch side (odd: a patch has a centre cell)
    w: int = 10  # patches along a window side
    # cells between the tiling shifts of dense inference; 1: every cell is a token centre
    dense_stride: int = 3

    @field_validator("m")
    @classmethod
    def _odd(cls, value: int) -> int:
        if value < 1 or value % 2 == 0:
            raise ValueError(f"patch size M must be a positive odd number, got {value}")
        return value

    @field_validator("w")
    @classmethod
    def _at_least_one(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"window size W must be >= 1, got {value}")
        return value

    @model_validator(mode="after")
    def _stride_fits(self) -> PatchConfig:
        if not 1 <= self.dense_stride <= self.m:
            raise ValueError(f"dense_stride must lie in [1, M={self.m}], got {self.dense_stride}")
        return self


class ModelConfig(_Section):
    """The encoder f (paper III-C) and the ablation's CNNs."""

    encoder: Literal["lw_transformer", "resnet18", "alexnet"] = "lw_transformer"
    dim: int = 32  # D, embedding size
    depth: int = 8  # transformer blocks
    heads: int = 4  # attention heads (D must divide by it)

    @model_validator(mode="after")
    def _heads_divide(self) -> ModelConfig:
        if self.dim < 1 or self.heads < 1 or self.dim % self.heads:
            raise ValueError(f"dim {self.dim} must be a positive multiple of heads {self.heads}")
        return self


class LearningConfig(_Section):
    """Prototype-based contrastive label disambiguation (paper III-D, IV-C)."""

    k: int = 12  # K, traversability classes / prototypes (the paper's is 4)
    queue: CountInt = 81920  # Q, length of the embedding and predicted-label queues
    # warm-up epochs (PiCO's prot_start): own key as only L_cont positive, argmax labels
    warmup_epochs: int = 14
    loss: Literal["sum", "cont", "cls"] = "sum"  # L_sum, L_cont alone, L_cls alone
    lr: PositiveFloat = 0.02
    epochs: CountInt = 50
    batch_size: CountInt = 32  # windows a step
    key_frames: CountInt = 50  # training frames spread along the training sequence
    windows_per_frame: CountInt = 8  # random-offset windows drawn from a key frame per epoch
    seed: int = 0
    workers: int = 1  # DataLoader worker processes (0: windows made in the training process)
    device: str = "auto"  # "auto" (CUDA if present), "cpu", "cuda", "cuda:1", ...
    min_positives: NonNegativeInt = 20  # fewest valid positive tokens in the key frames

    @field_validator("k")
    @classmethod
    def _k(cls, value: int) -> int:
        if value < 2:
            raise ValueError(
                f"K must be >= 2 (one class of driven terrain and others), got {value}"
            )
        return value


class GroundTruthConfig(_Section):
    """Ground-truth maps from annotated scans (paper IV-B, docs/design.md §8)."""

    past_frames: int = 20  # annotated scans merged before t
    future_frames: int = 20  # and after t
    # class names per level (docs/design.md §8); None: the reader's table (data/ontology.py)
    traversable: list[str] | None = None
    risky: list[str] | None = None
    ignored: list[str] | None = None


class LevelsConfig(_Section):
    """K classes -> traversability levels (``levels/policy.py``); the platform's lines are
    ``vehicle.max_step``, ``max_slope`` and ``max_brush_height`` (``docs/platform.md``)."""

    # explicit level per class, K entries (``--levels FILE``); None: the policy's class table
    mapping: list[Literal["traversable", "risky", "non_traversable"]] | None = None
    # √Σ̂ / δz below which a cell is rigid (points uniform over δz give 0.29)
    rigid_penetration: float = Field(default=0.16, ge=0.0)
    # quantile of δz and θ_n over the driven cells that gives the ground and slope lines
    driven_quantile: float = Field(default=0.95, gt=0.0, le=1.0)
    # per-cell stages after the class table, each on a cell's own evidence (levels/policy.py)
    stages: list[Literal["beyond_drive", "risky_cells", "risky_fallback"]] = [
        "beyond_drive",
        "risky_fallback",
    ]
    beyond_drive_factor: PositiveFloat = 2.0  # × the drive's 0.99 cost quantile: non-trav.
    # a class's level from its cells' kinds: the most common kind, or the median kind
    vote: Literal["plurality", "median"] = "plurality"
    # compliant cells above the ground line and steeper than the slope line: non-traversable
    steep_compliant: bool = False


class BaselineConfig(_Section):
    """The comparison methods (terracld.baselines); thresholds from the drive, not hand-set."""

    rule_risky_factor: float = 3.0  # risky up to this multiple of the traversable threshold
    ordae_grey: tuple[float, float] = (0.3, 0.7)  # p(drivable) below: obstacle; above: drivable

    @field_validator("ordae_grey")
    @classmethod
    def _grey(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not 0.0 <= value[0] <= value[1] <= 1.0:
            raise ValueError(f"grey band must satisfy 0 <= lo <= hi <= 1, got {value}")
        return value


class StreamConfig(_Section):
    """``terracld stream``: prediction frame by frame at LiDAR rate, and its map export."""

    rate: float = Field(10.0, gt=0)  # Hz, LiDAR rate the stream must keep up with
    # tiling stride of dense prediction while streaming; None: patch.dense_stride
    dense_stride: int | None = Field(6, ge=1)
    cells: Literal["elevation", "observed"] = "elevation"  # cells classified (as cld / predict)
    # torch intra-op threads while streaming; 0: torch's default
    threads: int = Field(1, ge=0)
    map_frame: str = "map"  # world frame of the poses: the exported maps', --bag, --foxglove
    odom_frame: str | None = None  # a name: map -> odom (identity) and odom -> base_link on /tf
    # the distilled student, the LW-Transformer at dense_stride, or auto: student if present
    predictor: Literal["auto", "student", "teacher"] = "auto"
    student: str | None = None  # path of a student.pt; None: student.pt beside model.pt


class LearnConfig(_Section):
    """``terracld stream --learn``: the learner beside the stream (stream/learner.py)."""

    snapshot_every_s: float = Field(30.0, gt=0)  # s of drive between published snapshots
    reservoir: int = Field(50, ge=2)  # key frames held (learning.key_frames of an offline run)
    horizon_s: float = Field(300.0, gt=0)  # s of drive the schedule spans learning.epochs over
    # the loop's tiling stride while learning (one core shared with nothing): null, patch.m
    dense_stride: int | None = Field(None, ge=1)
    final_round_s: float = Field(60.0, gt=0)  # s, the learner's last round and model at the end


class DistillConfig(_Section):
    """``terracld distill``: the per-cell student of the LW-Transformer (learning/distill.py)."""

    val_frames: str = "0:100000:30"  # frames of the validation drive that choose the epoch
    with_training: bool = True  # train and experiment write a student beside model.pt


class Ros2Config(_Section):
    """``terracld ros2``: the live node's timing (its topics: ``--remap``, docs/ros.md)."""

    # s, a scan takes its pose from odometry no farther than this before and after its stamp
    pose_tolerance_s: float = Field(0.2, gt=0)
    status_every_s: float = Field(5.0, ge=0)  # s between status lines (and latency.json); 0: none


class OdometryConfig(_Section):
    """``terracld odometry``: LiDAR odometry with KISS-ICP (odometry/, docs/platform.md)."""

    voxel_size: PositiveFloat = 1.0  # m, KISS-ICP's map voxel (its rule: max_range / 100)
    min_range: NonNegativeFloat = 1.0  # m, nearer returns (the vehicle itself) are dropped
    max_range: PositiveFloat = 100.0  # m, farther returns are dropped
    deskew: bool = True  # motion-correct a scan by its per-point times, where it has them
    correct_kitti: bool = False  # KISS-ICP's KITTI scan correction (HDL-64E elevation, 0.22°)
    max_speed: PositiveFloat = 5.0  # m/s, the platform's top speed
    max_accel: PositiveFloat = 50.0  # m/s², past any ground vehicle (tyres grip to ~10)
    threads: NonNegativeInt = 1  # KISS-ICP's tbb threads; 0: every core
    # kiss-icp: a sequence without poses of its own takes KISS-ICP's (odometry/estimate.py)
    poses: Literal["recorded", "kiss-icp"] = "recorded"

    @model_validator(mode="after")
    def _ranges(self) -> OdometryConfig:
        if self.min_range >= self.max_range:
            raise ValueError(
                f"min_range {self.min_range} m must be below max_range {self.max_range} m"
            )
        return self


class TerraConfig(_Section):
    """Every parameter of the pipeline; the defaults are the paper's."""

    data: DataConfig = Field(default_factory=DataConfig)
    grid: GridConfig = Field(default_factory=GridConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    terrain: TerrainConfig = Field(default_factory=TerrainConfig)
    labels: LabelConfig = Field(default_factory=LabelConfig)
    patch: PatchConfig = Field(default_factory=PatchConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    learning: LearningConfig = Field(default_factory=LearningConfig)
    ground_truth: GroundTruthConfig = Field(default_factory=GroundTruthConfig)
    baselines: BaselineConfig = Field(default_factory=BaselineConfig)
    levels: LevelsConfig = Field(default_factory=LevelsConfig)
    stream: StreamConfig = Field(default_factory=StreamConfig)
    distill: DistillConfig = Field(default_factory=DistillConfig)
    learn: LearnConfig = Field(default_factory=LearnConfig)
    ros2: Ros2Config = Field(default_factory=Ros2Config)
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)

    @model_validator(mode="after")
    def _window_fits(self) -> TerraConfig:
        window_cells = self.patch.m * self.patch.w
        if window_cells > self.grid.n_cells:
            raise ValueError(
                f"a window of {self.patch.w}x{self.patch.w} patches of {self.patch.m} cells "
                f"({window_cells} cells) is larger than the {self.grid.n_cells}-cell map"
            )
        return self

    @model_validator(mode="after")
    def _fits_in_memory(self) -> TerraConfig:
        from terracld.limits import memory_problems

        problems = memory_problems(self)
        if problems:
            raise ValueError(problems[0])
        return self


# Keys that the code fixes (docs/decisions/settings.md): key -> (its value, where it lives).
RETIRED: dict[str, tuple[Any, str]] = {
    "data.keep_padding": (False, "the readers drop a scan's (0, 0, 0) no-return rows"),
    "data.ros.ros_distro": ("ros2_humble", "terracld.data.rosbag.TYPESTORE"),
    "terrain.bgk_length_scale": (0.6, "terracld.mapping.bgk.LENGTH_SCALE"),
    "terrain.bgk_sigma0": (1.0, "terracld.mapping.bgk.SIGMA0"),
    "terrain.bilateral_sigma": (0.15, "terracld.mapping.bgk.BILATERAL_SIGMA"),
    "learning.m_theta": (0.999, "terracld.learning.schedule.M_THETA"),
    "learning.m_l": (0.99, "terracld.learning.schedule.M_L_START"),
    "learning.m_p": (0.99, "terracld.learning.step.M_P"),
    "learning.lam": (0.5, "terracld.learning.step.LAMBDA"),
    "learning.tau": (0.07, "terracld.learning.contrastive.TAU"),
    "baselines.rule_quantile": (0.95, "terracld.baselines.rule.QUANTILE"),
    "baselines.ordae_obstacle_height": (0.5, "terracld.baselines.ordae.OBSTACLE_HEIGHT"),
    "stream.base_frame": ("base_link", "terracld.stream.sinks.BASE_FRAME"),
    "stream.sensor_frame": ("lidar", "terracld.stream.sinks.SENSOR_FRAME"),
    "stream.global_radius": (500.0, "terracld.stream.mosaic.RADIUS"),
    "stream.student_dtype": ("auto", "terracld.learning.student_model.STUDENT_DTYPE"),
    "distill.train_frames": ("0:100000:10", "terracld distill --frames"),
    "distill.epochs": (30, "terracld distill --epochs"),
    "learn.keep": (20, "terracld.stream.learner.SNAPSHOTS_KEPT"),
    "learn.key_every_s": (1.0, "terracld.stream.live.KEY_EVERY_S"),
    "ros2.points_topic": ("/points", "terracld.ros2.node.POINTS_TOPIC; rename it with --remap"),
    "ros2.odom_topic": ("/odom", "terracld.ros2.node.ODOM_TOPIC; rename it with --remap"),
    "ros2.levels_topic": ("/terracld/levels", "terracld.ros2.node.LEVELS_TOPIC; --remap"),
    "ros2.terrain_topic": ("/terracld/terrain", "terracld.ros2.node.TERRAIN_TOPIC; --remap"),
    "odometry.min_points": (300, "terracld.odometry.checks.MIN_POINTS"),
    "odometry.min_overlap": (0.3, "terracld.odometry.checks.MIN_OVERLAP"),
}


def _without_retired(tree: dict[str, Any], source: str) -> dict[str, Any]:
    """``tree`` less the :data:`RETIRED` keys: one warning line for those at their fixed values,
    a ConfigError for one set to another."""
    ignored = []
    for key, (fixed, where) in RETIRED.items():
        *sections, name = key.split(".")
        path = [tree]
        for section in sections:
            node = path[-1].get(section)
            path.append(node if isinstance(node, dict) else {})
        if name not in path[-1]:
            continue
        if path[-1][name] != fixed:
            raise ConfigError(
                f"{source}: {key}: not a setting, fixed at {fixed!r} ({where}; "
                "docs/decisions/settings.md)"
            )
        ignored.append(key)
        node = {k: v for k, v in path[-1].items() if k != name}
        for parent, section in zip(reversed(path[:-1]), reversed(sections), strict=True):
            node = {**parent, section: node}
        tree = node
    if ignored:
        log.warning(
            "%s: ignored, fixed at the values given (docs/decisions/settings.md): %s",
            source,
            ", ".join(ignored),
        )
    return tree


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: what is wrong and where (line and column, from 1)."""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or str(exc)
    problem = " ".join(str(problem).split())
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    if mark is None:
        return problem
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"


def parse_override(text: str) -> dict[str, Any]:
    """``"grid.cell_size=0.1"`` -> ``{"grid": {"cell_size": 0.1}}`` (the value read as YAML)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r}: expected section.key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        problem = yaml_problem(exc)
        raise ConfigError(f"override {text!r}: value is not valid YAML ({problem})") from None
    tree: dict[str, Any] = {}
    node = tree
    parts = key.strip().split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return tree


def _describe(exc: ValidationError, source: str) -> str:
    problems = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "config"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        problems.append(f"{where}: {msg}" if err["loc"] else msg)
    return f"{source}: invalid configuration: " + "; ".join(problems)


def load_config(
    path: str | Path | None = None,
    overrides: Iterable[str] = (),
    base: dict[str, Any] | None = None,
) -> TerraConfig:
    """Defaults, then ``base``, then the YAML file at ``path``, then ``overrides``; validated."""
    overrides = list(overrides)
    tree: dict[str, Any] = dict(base or {})
    source = "configuration"
    if path is not None:
        path = Path(path)
        source = str(path)
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder; --config names a YAML file")
        try:
            loaded = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: config file not found") from None
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read the config file ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(
                f"{path}: not a text file (byte {exc.start} is not UTF-8): a config is YAML text"
            ) from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML ({yaml_problem(exc)})") from None
        if loaded is not None and not isinstance(loaded, dict):
            raise ConfigError(f"{path}: a config file holds a mapping of sections")
        tree = _merge(tree, loaded or {})
    for text in overrides:
        tree = _merge(tree, parse_override(text))
    if overrides and source == "configuration":
        source = "--set"
    elif overrides:
        source = f"{source} with --set"
    tree = _without_retired(tree, source)
    try:
        return TerraConfig.model_validate(tree)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, source)) from None


def config_to_yaml(config: BaseModel) -> str:
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def write_resolved_config(config: BaseModel, out_dir: str | Path) -> Path:
    """Write the resolved configuration as ``OUT/config.yaml``; returns its path."""
    path = Path(out_dir) / "config.yaml"
    atomic_write_text(path, config_to_yaml(config))
    return path
