"""Configuration of the simulator: world, LiDAR, routes, pose noise.

One :class:`SimConfig` holds everything a simulated dataset depends on; with the same config
(seed included) the simulator writes the same bytes. Loaded from YAML (``--config FILE``), the
resolved config is written beside the data as ``OUT/sim_config.yaml``.

Units are in the field comments: metres (m), degrees (deg), radians (rad), seconds (s), Hz.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from terracld.config import VehicleConfig, yaml_problem
from terracld.errors import ConfigError
from terracld.validators import CountInt, NonNegativeFloat, NonNegativeInt, PositiveFloat

WorldStyle = Literal["meadow", "gobi", "hills"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class WorldConfig(_Section):
    """A square procedural world centred on the origin; the style picks terrain and objects."""

    style: WorldStyle = "meadow"
    size: PositiveFloat = 160.0  # m, side of the square world
    cell: PositiveFloat = 0.2  # m, heightfield and class raster resolution
    relief: float | None = None  # m, std of the rolling terrain height; None: the style's
    relief_wavelength: float | None = None  # m, typical hill size; None: the style's
    density: NonNegativeFloat = 1.0  # multiplier of every object density of the style
    size_scale: PositiveFloat = 1.0  # multiplier of every object size of the style
    # Per-kind density overrides, objects per hectare (kinds: see objects.KINDS).
    densities: dict[str, float] = Field(default_factory=dict)


class LidarConfig(_Section):
    """A spinning multi-beam LiDAR (defaults: the RELLIS-3D Ouster OS1-64); beam elevations
    spaced evenly from ``elevation_max`` down to ``elevation_min``."""

    beams: CountInt = 64
    columns: CountInt = 2048  # RELLIS-3D records 2048; 1024 is the sensor's other mode
    elevation_max: float = 17.0  # deg, the top beam (measured on the real frames)
    elevation_min: float = -16.4  # deg, the bottom beam
    elevations: list[float] | None = None  # deg, explicit beam table (top first); overrides
    # deg, per-beam azimuth offsets, repeated over the beams (the OS1's staggered columns)
    azimuth_offsets: list[float] = Field(default_factory=lambda: [-2.08, -0.86, 0.42, 2.52])
    rate: PositiveFloat = 10.0  # Hz, scans a second
    min_range: float = 0.8  # m, nearer returns are dropped
    max_range: PositiveFloat = 120.0  # m, farther returns are dropped
    range_noise: float = 0.02  # m, std of the Gaussian range noise
    # 1/m, extinction σ of vegetation volumes: a chord of length d passes with exp(-σ d)
    extinction: dict[str, float] = Field(
        default_factory=lambda: {"grass": 5.0, "bush": 3.0, "tree": 1.2}
    )
    # Probability that a return from a surface of this class is lost (specular water).
    dropout: dict[str, float] = Field(default_factory=lambda: {"water": 0.9, "puddle": 0.2})
    # Mean intensity of a return of each class (units of the real frames), log-normal spread.
    intensity: dict[str, float] = Field(
        default_factory=lambda: {
            "grass": 0.0061,
            "tree": 0.0012,
            "bush": 0.0017,
            "concrete": 0.0045,
            "asphalt": 0.0030,
            "puddle": 0.0032,
            "water": 0.0020,
            "mud": 0.0025,
            "dirt": 0.0050,
            "rubble": 0.0040,
            "fence": 0.0035,
            "log": 0.0020,
        }
    )
    intensity_spread: float = 0.3  # std of log(intensity)
    # diffuse reflectivity at 865 nm of each class (others: 0.3), see detection_threshold
    reflectivity: dict[str, float] = Field(
        default_factory=lambda: {
            "grass": 0.5,
            "tree": 0.12,
            "bush": 0.2,
            "concrete": 0.6,
            "asphalt": 0.15,
            "dirt": 0.4,
            "mud": 0.2,
            "puddle": 0.3,
            "water": 0.05,
            "fence": 0.3,
            "log": 0.3,
            "rubble": 0.4,
            "pole": 0.4,
        }
    )
    detection_threshold: float = 6.25e-5  # 1/m², least reflectivity·cos(incidence)/range²
    detection_spread: float = 0.3  # std of log(threshold) from return to return
    body_margin: float = 0.1  # m, returns inside the vehicle's box grown by this are removed
    body_height: float = 1.2  # m, top of the vehicle's box above {B}

    def elevation_table(self) -> list[float]:
        """Beam elevations in degrees, top beam first."""
        if self.elevations is not None:
            if len(self.elevations) != self.beams:
                raise ConfigError(
                    f"lidar.elevations has {len(self.elevations)} values for {self.beams} beams"
                )
            return list(self.elevations)
        if self.beams == 1:
            return [self.elevation_max]
        step = (self.elevation_max - self.elevation_min) / (self.beams - 1)
        return [self.elevation_max - i * step for i in range(self.beams)]


class RouteConfig(_Section):
    """Human-like routes: smooth, at driving speed, on ground a driver would choose."""

    speed: PositiveFloat = 2.0  # m/s, cruising speed on straight ground
    min_speed: PositiveFloat = 0.5  # m/s, speed in the tightest turns
    turn_slowdown: float = 4.0  # m, speed = cruise / (1 + this * curvature), curvature in 1/m
    max_yaw_rate: float = 0.6  # rad/s, slower still where the heading would turn faster
    margin: float = 0.4  # m, clearance beyond half the vehicle width to any obstacle
    waypoint_spacing: PositiveFloat = 18.0  # m, mean distance between the driver's waypoints
    smoothing: float = 2.0  # m, std of the Gaussian that smooths the planned path
    slope_cost: float = 4.0  # cost per unit of terrain slope, added to 1 per metre driven
    grass_cost: float = 1.0  # cost per metre of grass height, added to 1 per metre driven


class PoseNoiseConfig(_Section):
    """What a real pose source adds: white noise and a slow random-walk drift."""

    enabled: bool = False
    position_std: float = 0.02  # m, white noise on x, y, z
    yaw_std: float = 0.002  # rad, white noise on yaw
    drift_per_metre: float = 0.005  # m of position random walk per metre driven (std)
    yaw_drift_per_metre: float = 0.0005  # rad of yaw random walk per metre driven (std)


class SimConfig(_Section):
    """A whole simulated dataset: one world, ``sequences`` routes over it, ``frames`` each."""

    seed: NonNegativeInt = 0
    frames: CountInt = 600  # scans a sequence
    # routes, each on its own ground: 00000 trains, 00001 validates, 00002 (and any more) test
    sequences: CountInt = 3
    world: WorldConfig = Field(default_factory=WorldConfig)
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    route: RouteConfig = Field(default_factory=RouteConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    pose_noise: PoseNoiseConfig = Field(default_factory=PoseNoiseConfig)
    preview_frame: int | None = None  # frame of sequence 00000 drawn as scan.png; None: middle


def quick_config(
    seed: int = 0, style: WorldStyle = "meadow", frames: int = 4, sequences: int = 3
) -> SimConfig:
    """A tiny dataset for tests: a 60 m world, a 64 × 256 LiDAR, a few frames per sequence
    (training, validation and test routes by default)."""
    return SimConfig(
        seed=seed,
        frames=frames,
        sequences=sequences,
        world=WorldConfig(style=style, size=60.0, cell=0.25),
        lidar=LidarConfig(columns=256, max_range=60.0),
        route=RouteConfig(waypoint_spacing=10.0),
    )


def load_sim_config(path: str | Path | None = None, **overrides: Any) -> SimConfig:
    """Defaults, then the YAML file at ``path``, then keyword overrides of top-level fields."""
    tree: dict[str, Any] = {}
    source = "simulator configuration"
    if path is not None:
        path = Path(path)
        source = str(path)
        try:
            loaded = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: config file not found") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML ({yaml_problem(exc)})") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read as YAML ({exc})") from None
        if loaded is not None and not isinstance(loaded, dict):
            raise ConfigError(f"{path}: a simulator config holds a mapping of sections")
        tree = dict(loaded or {})
    for key, value in overrides.items():
        if isinstance(value, dict):
            tree[key] = {**tree.get(key, {}), **value}
        else:
            tree[key] = value
    try:
        return SimConfig.model_validate(tree)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"]) or "config"
            msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
            problems.append(f"{where}: {msg.removeprefix('Value error, ')}")
        raise ConfigError(f"{source}: invalid configuration: " + "; ".join(problems)) from None
