import re
from pathlib import Path

import pytest
import yaml

from terracld.config import (
    RETIRED,
    TerraConfig,
    load_config,
    parse_override,
    write_resolved_config,
)
from terracld.errors import ConfigError
from terracld.learning.contrastive import TAU
from terracld.learning.schedule import M_L_DECAY_START, M_L_START, M_THETA
from terracld.learning.step import LAMBDA, M_P
from terracld.learning.trainer import MOMENTUM, WEIGHT_DECAY

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO.parent / "shared" / "paper" / "contrastive-label-disambiguation.tex"
# A number as the paper writes it: 0.02, 81920, 1e^{-5}, or a word.
NUMBER = r"(\d+(?:\.\d+)?(?:e\^\{-?\d+\})?|two|four|eight)"
WORDS = {"two": 2, "four": 4, "eight": 8}


def paper_text() -> str:
    """The paper's LaTeX source on one line (its sentences wrap anywhere)."""
    if not PAPER.is_file():
        pytest.skip(f"the paper's LaTeX source is not at {PAPER}")
    return " ".join(PAPER.read_text(encoding="utf-8").split())


def said(text: str, phrase: str) -> float | tuple[float, ...]:
    """The numbers at the ``#`` of ``phrase`` (LaTeX as written) where the paper says it."""
    pattern = NUMBER.join(re.escape(part) for part in phrase.split("#"))
    found = re.findall(pattern, text)
    assert len(found) == 1, f"the paper says {phrase!r} {len(found)} times, not once"
    tokens = found[0] if isinstance(found[0], tuple) else (found[0],)
    values = tuple(
        WORDS[t] if t in WORDS else float(t.replace("e^{", "e").replace("}", "")) for t in tokens
    )
    return values[0] if len(values) == 1 else values


def plain(cell: str) -> str:
    r"""A table cell of the paper as plain text: ``\multirow{2}{*}{$\bm{F}$}`` is ``F``,
    ``$\mathcal{L}_{\mathrm{sum}}$`` is ``L_sum``; citations left out."""
    cell = re.sub(r"\\multirow\{\d+\}\{\*\}\{(.*)\}", r"\1", cell.strip())
    cell = re.sub(r"\\cite\{[^}]*\}", "", cell)
    cell = re.sub(r"\\mathcal\{L\}_\{\\mathrm\{(\w+)\}\}", r"L_\1", cell)
    cell = re.sub(r"\\(?:bm|textbf|mathrm)\{([^{}]*)\}", r"\1", cell)
    return cell.replace("$", "").strip()


def table_rows(text: str, label: str) -> list[list[str]]:
    r"""The body rows (below the header) of the paper's table ``label``, cells as plain text; an
    empty cell of the first columns is the ``\multirow`` above it."""
    end = text.index(rf"\label{{{label}}}")
    start = text.rindex(r"\begin{tabular}", 0, end)
    body = text[text.index(r"\midrule", start) : text.index(r"\bottomrule", start)]
    rows: list[list[str]] = []
    for line in body.replace(r"\midrule", "").split(r"\\"):
        if not line.strip():
            continue
        cells = [plain(c) for c in line.split("&")]
        above = rows[-1] if rows else cells
        rows.append([c or above[i] for i, c in enumerate(cells)])
    return rows


def test_defaults_are_the_papers_values():
    """The defaults are the hyper-parameters the paper gives (its implementation details, the
    encoder of III-C, the training data of IV-A), read from its LaTeX source."""
    text = paper_text()
    cfg = TerraConfig()
    lc = cfg.learning
    paper_and_ours = [
        (r"resolution of each grid cell to $#\mathrm{m} \times", cfg.grid.cell_size),
        (r"the map size is set to $#\mathrm{m} \times", cfg.grid.size),
        (r"($M = #$)", cfg.patch.m),
        (r"($W = #$)", cfg.patch.w),
        (r"The dimensionality $D$ of the embedding is set to #.", cfg.model.dim),
        (r"$\bm{E}$ is then fed into # transformer blocks", cfg.model.depth),
        (r"queue $\bm{Q}_l$ are kept as #.", lc.queue),
        (r"$m_{\theta}$ and $m_{p}$ are set to # and #, respectively", (M_THETA, M_P)),
        (r"The initial momentum coefficient $m_{l}$ is set to #,", M_L_START),
        (r"decays polynomially after the initial # epochs", M_L_DECAY_START),
        (r"we set $\tau$ to #, and $\lambda$ to #.", (TAU, LAMBDA)),
        (r"with a weight decay of $#$, a momentum of #,", (WEIGHT_DECAY, MOMENTUM)),
        (r"an initial learning rate of #.", lc.lr),
        (r"The network is trained for # epochs", lc.epochs),
        (r"we select # key-frames from sequence 01 for training", lc.key_frames),
    ]
    for phrase, ours in paper_and_ours:
        assert said(text, phrase) == ours, phrase
    assert cfg.grid.n_cells * cfg.grid.cell_size == pytest.approx(cfg.grid.size)

    # K: the one default that is not the paper's, said so where the defaults are explained,
    # and the paper's value is among the K the ablation runs.
    from terracld.experiment.ablation import GROUPS

    k = said(text, r"we choose $K = #$ as the optimal number of prototypes")
    assert lc.k != k
    learning_md = " ".join((REPO / "docs" / "learning.md").read_text().split())
    assert f"**K = {lc.k}** (`learning.k`; the paper's K is {k:g})" in learning_md
    assert f"k{k:g}" in [name for name, _ in GROUPS["k"]]


def test_the_papers_tables_printed_beside_ours_are_the_papers():
    """experiment/paper.py's Tables I and II are the paper's, row for row, read from its LaTeX
    source."""
    from terracld.experiment.paper import (
        ENCODER_NAMES,
        INPUT_NAMES,
        LOSS_NAMES,
        TABLE_I,
        TABLE_II,
    )

    text = paper_text()
    names = [{v: k for k, v in table.items()} for table in (INPUT_NAMES, ENCODER_NAMES, LOSS_NAMES)]
    table_i = {
        tuple(names[c][row[c]] for c in range(3)): (float(row[3]), float(row[4]))
        for row in table_rows(text, "tabel_ablation_study")
    }
    assert len(table_i) == 7 and table_i == TABLE_I
    methods = {"Rule-based": "rule", "ORDAE-Net": "ordae", "Ours": "cld"}
    table_ii = {
        methods[name]: (float(pa), float(miou))
        for name, pa, miou in table_rows(text, "tabel_comparison")
    }
    assert len(table_ii) == 3 and table_ii == TABLE_II
    assert table_i[("full", "lw_transformer", "sum")] == table_ii["cld"]  # one run, both tables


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


def test_a_retired_key_at_its_value_is_a_warning_and_set_otherwise_an_error(tmp_path, caplog):
    path = tmp_path / "old.yaml"
    path.write_text("learning:\n  tau: 0.07\n  k: 6\ndata:\n  ros:\n    ros_distro: ros2_humble\n")
    with caplog.at_level("WARNING", logger="terracld.config"):
        assert load_config(path) == load_config(overrides=["learning.k=6"])
    (line,) = [record.getMessage() for record in caplog.records]
    want = "ignored, fixed at the values given (docs/decisions/settings.md): "
    assert line.endswith(want + "data.ros.ros_distro, learning.tau")
    with pytest.raises(
        ConfigError, match=r"^--set: learning.m_p: not a setting, fixed at 0.99 "
    ) as err:
        load_config(overrides=["learning.m_p=0.9"])
    assert "\n" not in str(err.value)


def test_a_retired_key_is_no_field_and_its_constant_holds_the_value_it_had():
    import importlib

    defaults = TerraConfig().model_dump()
    for key, (value, where) in RETIRED.items():
        *sections, name = key.split(".")
        node = defaults
        for section in sections:
            node = node[section]
        assert name not in node, key
        ref = where.split(";")[0]
        if ref.startswith("terracld.") and " " not in ref:
            module, constant = ref.rsplit(".", 1)
            assert getattr(importlib.import_module(module), constant) == value, key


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
