"""Maps: parsing, validation, built-ins, shortest paths."""

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dronenav_mj.maps import (
    GridMap,
    astar_path,
    bfs_path,
    dead_ends,
    load_map,
    optimal_length,
    parse_movingai,
    parse_text,
    random_map,
)

SMALL = """\
..G
.#.
S..
"""


def test_text_orientation_first_line_is_north():
    grid = parse_text(SMALL)
    assert grid.size == 3
    assert grid.start == (0, 0)
    assert grid.goal == (2, 2)
    assert grid.obstacles == frozenset({(1, 1)})


def test_text_round_trip_builtins_and_random():
    for spec in ["paper10", "open10", "random:12:0.2:7", "random:7:0.3:1"]:
        grid = load_map(spec)
        again = parse_text(grid.to_text())
        assert again == grid


def test_paper10_properties():
    grid = load_map("paper10")
    assert grid.size == 10 and grid.start == (0, 0) and grid.goal == (9, 9)
    assert 15 <= len(grid.obstacles) <= 20
    assert optimal_length(grid) > 18  # strictly longer than the Manhattan distance
    assert dead_ends(grid)


def test_random_map_deterministic_and_solvable():
    a = load_map("random:12:0.2:7")
    b = load_map("random:12:0.2:7")
    c = load_map("random:12:0.2:8")
    assert a == b and a != c
    assert bfs_path(a) is not None


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "empty map"),
        ("S.\n.G\n..\n", "square"),
        ("S..\n.G\n...\n", ":2: row has 2 columns"),
        ("S.x\n...\n..G\n", ":1:3: unknown character 'x'"),
        ("...\n...\n..G\n", "no 'S'"),
        ("S..\n...\n...\n", "no 'G'"),
        ("S.S\n...\n..G\n", ":1:3: second 'S'"),
        ("S.G\n...\nG..\n", ":3:1: second 'G'"),
        ("S#.\n##.\n..G\n".replace("..G", "#.G"), "not reachable"),
    ],
)
def test_malformed_text(text, fragment):
    with pytest.raises(ValueError, match=None) as info:
        parse_text(text, "m.txt")
    assert fragment in str(info.value)
    assert str(info.value).startswith("m.txt")


def test_file_errors(tmp_path: Path):
    binary = tmp_path / "bin.txt"
    binary.write_bytes(b"S.\x00\n.G\n")
    with pytest.raises(ValueError, match="binary data"):
        load_map(binary)
    latin = tmp_path / "latin.txt"
    latin.write_bytes(b"S.\n.\xe9\n")
    with pytest.raises(ValueError, match=r"latin.txt:2: not UTF-8"):
        load_map(latin)
    with pytest.raises(ValueError, match="neither a built-in map"):
        load_map(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="is a directory"):
        load_map(tmp_path)


def test_movingai_format(tmp_path: Path):
    text = "type octile\nheight 4\nwidth 4\nmap\n....\n.@@.\n.T..\n....\n"
    path = tmp_path / "tiny.map"
    path.write_text(text)
    with pytest.raises(ValueError, match="no start/goal"):
        load_map(path)
    grid = load_map(path, start=(0, 0), goal=(3, 3))
    assert grid.obstacles == frozenset({(1, 2), (2, 2), (1, 1)})
    with pytest.raises(ValueError, match=r":6:2: unknown character"):
        parse_movingai(text.replace(".@@.", ".x@."), "t.map", (0, 0), (3, 3))
    with pytest.raises(ValueError, match="header lacks 'width'"):
        parse_movingai("type octile\nheight 4\nmap\n", "t.map", (0, 0), (3, 3))


def test_gridmap_validation():
    with pytest.raises(ValueError, match="at least 2"):
        GridMap(1, frozenset(), (0, 0), (0, 0))
    with pytest.raises(ValueError, match="exceeds the maximum"):
        GridMap(100000, frozenset(), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="start .* is on an obstacle"):
        GridMap(3, frozenset({(0, 0)}), (0, 0), (2, 2))
    with pytest.raises(ValueError, match="outside"):
        GridMap(3, frozenset(), (0, 0), (3, 3))
    with pytest.raises(ValueError, match="same cell"):
        GridMap(3, frozenset(), (1, 1), (1, 1))
    with pytest.raises(ValueError, match="not reachable"):
        GridMap(3, frozenset({(1, 0), (1, 1), (1, 2)}), (0, 0), (2, 2))


def test_astar_path_is_a_valid_path():
    grid = load_map("paper10")
    path = astar_path(grid)
    assert path[0] == grid.start and path[-1] == grid.goal
    for a, b in zip(path, path[1:]):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
        assert grid.is_free(b)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 14),
    density=st.floats(0.0, 0.45),
    seed=st.integers(0, 10_000),
    pair=st.integers(0, 10_000),
)
def test_astar_equals_bfs(n, density, seed, pair):
    grid = random_map(n, density, seed)
    cells = sorted(grid.reachable_from(grid.start))
    goal = cells[pair % len(cells)]
    a, b = astar_path(grid, grid.start, goal), bfs_path(grid, grid.start, goal)
    assert (a is None) == (b is None)
    assert len(a) == len(b)
