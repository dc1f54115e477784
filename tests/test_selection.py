import pytest

from terracld.data.selection import parse_selection
from terracld.errors import TerraError

HAVE = list(range(0, 100))


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("all", HAVE),
        (None, HAVE),
        ("0-4", [0, 1, 2, 3, 4]),
        ("0:20:5", [0, 5, 10, 15]),
        ("90:", list(range(90, 100))),
        ("3,1,2,3", [1, 2, 3]),
        ("0-1,50:60:5,99", [0, 1, 50, 55, 99]),
    ],
)
def test_specs(spec, expected):
    assert parse_selection(spec, HAVE) == expected


def test_ranges_take_only_existing_frames():
    assert parse_selection("0-200", [1, 104]) == [1, 104]


@pytest.mark.parametrize("spec", ["5-1", "abc", "1,,2", "0:10:0", "150", "200-300"])
def test_bad_specs(spec):
    with pytest.raises(TerraError):
        parse_selection(spec, HAVE)
