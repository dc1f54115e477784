from pathlib import Path

import pytest
import yaml

from terracld.config import TerraConfig, load_config, parse_override, write_resolved_config
from terracld.errors import ConfigError
from terracld.learning.schedule import M_L_DECAY_START
from terracld.learning.trainer import MOMENTUM, WEIGHT_DECAY


def test_defaults_are_the_papers_values():
    cfg = TerraConfig()
    assert cfg.grid.cell_size == 0.2 and cfg.grid.size == 40.0 and cfg.grid.n_cells == 200
    assert (cfg.patch.m, cfg.patch.w) == (11, 10)
    assert (cfg.model.dim, cfg.model.depth) == (32, 8)
    lc = cfg.learning
    assert (lc.queue, lc.m_theta, lc.m_p, lc.m_l) == (81920, 0.999, 0.99, 0.99)
    assert lc.k == 12  # the one default that is not the paper's (4): chosen on validation routes
    assert (lc.tau, lc.lam, lc.lr) == (0.07, 0.5, 0.02)
    assert (MOMENTUM, WEIGHT_DECAY) == (0.9, 1e-5)
    assert (lc.epochs, lc.key_frames, M_L_DECAY_START) == (50, 50, 10)


def test_yaml_then_overrides(tmp_path: Path):
    path = tmp_path / "c.yaml"
    path.write_text("grid:\n  cell_size: 0.25\nlearning:\n  k: 6\n")
    cfg = load_config(path, ["learning.k=3", "model.depth=2"])
    assert cfg.grid.cell_size == 0.25 and cfg.grid.n_cells == 160
    assert cfg.learning.k == 3 and cfg.model.depth == 2


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("grid.cell_size=-0.2", "grid.cell_size: must be positive"),
        ("patch.m=10", "odd"),
        ("patch.w=0", "W must be >= 1"),
        ("learning.k=1", "K must be >= 2"),
        ("grid.size=40.1", "not a whole number"),
        ("grid.colour=3", "grid.colour: unknown key"),
        ("model.heads=5", "multiple of heads"),
    ],
)
def test_invalid_values_are_one_clear_error(override: str, needle: str):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_window_larger_than_map_is_rejected():
    with pytest.raises(ConfigError, match="larger than"):
        load_config(overrides=["grid.size=10"])


def test_bad_yaml_names_the_file(tmp_path: Path):
    path = tmp_path / "bad.yaml"
    path.write_text("grid: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml"):
        load_config(path)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")


def test_override_syntax():
    assert parse_override("a.b.c=[1, 2]") == {"a": {"b": {"c": [1, 2]}}}
    with pytest.raises(ConfigError):
        parse_override("no-equals-sign")


def test_resolved_config_round_trips(tmp_path: Path):
    cfg = load_config(overrides=["learning.k=5", "vehicle.track=1.3"])
    path = write_resolved_config(cfg, tmp_path / "run")
    again = TerraConfig.model_validate(yaml.safe_load(path.read_text()))
    assert again == cfg
    assert not list((tmp_path / "run").glob(".*tmp"))  # no temporary file left behind


def test_vehicle_contacts():
    cfg = TerraConfig()
    pts = cfg.vehicle.contact_points()
    assert len(pts) == 4 and pts[0] == (0.55, 0.6) and pts[3] == (-0.55, -0.6)
    with pytest.raises(ConfigError, match="four"):
        load_config(overrides=["vehicle.contacts=[[1, 1], [1, -1]]"])


def test_shipped_default_yaml_is_the_defaults():
    path = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
    assert load_config(path) == TerraConfig()
    # and it lists every key (a user reads it as the list of settings)
    assert yaml.safe_load(path.read_text()) == TerraConfig().model_dump(mode="json")


def test_atomic_output_has_the_usual_mode_and_no_leftovers(tmp_path: Path):
    import os

    from terracld.io import atomic_write_text

    atomic_write_text(tmp_path / "a.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~mask
    with pytest.raises(RuntimeError):
        from terracld.io import atomic_path

        with atomic_path(tmp_path / "b.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_basic_yaml_is_a_short_subset_of_the_defaults():
    path = Path(__file__).resolve().parents[1] / "configs" / "basic.yaml"
    assert load_config(path) == TerraConfig()  # every value it names is the default
    data = yaml.safe_load(path.read_text())
    assert sum(len(section) for section in data.values()) <= 30
