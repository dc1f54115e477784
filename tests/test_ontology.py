import numpy as np
import pytest

from terracld.data.ontology import RELLIS3D_LEVELS, Level, LevelTable, get_ontology


def test_rellis_level_lut_follows_the_papers_grouping():
    onto = get_ontology("rellis3d")
    lut = onto.point_level_lut(RELLIS3D_LEVELS)
    ids = {
        name: onto.id_of(name) for name in ("grass", "concrete", "bush", "fence", "tree", "void")
    }
    assert lut[ids["grass"]] == lut[ids["concrete"]] == Level.TRAVERSABLE
    assert lut[ids["bush"]] == lut[ids["fence"]] == Level.RISKY
    assert lut[ids["tree"]] == Level.NON_TRAVERSABLE
    assert lut[ids["void"]] == Level.UNKNOWN
    assert lut[onto.id_of("mud")] == Level.NON_TRAVERSABLE  # not listed: the paper's "otherwise"
    assert lut.dtype == np.uint8 and len(lut) == 1 << 16


def test_a_table_with_an_unknown_class_is_rejected():
    with pytest.raises(KeyError, match="sand"):
        get_ontology("rellis3d").point_level_lut(LevelTable(traversable=("sand",), risky=()))


def test_configurable_level_table(tmp_path):
    from conftest import write_rellis_sequence
    from terracld.config import load_config
    from terracld.data.factory import open_from_config
    from terracld.errors import ConfigError

    write_rellis_sequence(tmp_path)
    cfg = load_config(overrides=["ground_truth.risky=[bush, fence, mud]"])
    ds = open_from_config(tmp_path, cfg.data, cfg.ground_truth)
    assert ds.levels.risky == ("bush", "fence", "mud") and "grass" in ds.levels.traversable
    bad = load_config(overrides=["ground_truth.risky=[shrubbery]"])
    with pytest.raises(ConfigError, match="shrubbery"):
        open_from_config(tmp_path, bad.data, bad.ground_truth)
