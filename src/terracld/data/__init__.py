"""Dataset readers behind one interface, chosen by name (``open_dataset(root, reader=...)``)."""

from terracld.data import rellis3d, rosbag, semantickitti  # noqa: F401  (register the readers)
from terracld.data.base import DatasetReader, SequenceReader, open_dataset, reader_names
from terracld.data.frame import Frame
from terracld.data.ontology import Level, LevelTable, Ontology, get_ontology
from terracld.data.selection import parse_selection

__all__ = [
    "DatasetReader",
    "Frame",
    "Level",
    "LevelTable",
    "Ontology",
    "SequenceReader",
    "get_ontology",
    "open_dataset",
    "parse_selection",
    "reader_names",
]
