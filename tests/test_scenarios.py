"""Multi-drone scenarios: .scen files, agent: lines, random pairs, and their one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dronenav_mj import mapf
from dronenav_mj.maps import load_map, parse_text
from dronenav_mj.scenarios import load_scenario, parse_scen

AGENT_MAP = """\
.....
.#.#.
.....
.#.#.
.....
agent: 0,2 4,2

agent: 4,2 0,2
"""

# a 4x4 Moving AI map (first row = north) and a .scen in its coordinates (y down)
MOVINGAI = "type octile\nheight 4\nwidth 4\nmap\n....\n.@@.\n....\n....\n"
SCEN = "version 1\n0\tm.map\t4\t4\t0\t0\t3\t3\t6\n0\tm.map\t4\t4\t3\t3\t0\t0\t6\n"


def test_agent_lines_need_no_start_or_goal():
    grid = parse_text(AGENT_MAP, "m.txt")
    assert grid.agents == (((0, 2), (4, 2)), ((4, 2), (0, 2)))
    assert (grid.start, grid.goal) == ((0, 2), (4, 2))
    assert parse_text(grid.to_text()) == grid and parse_text(grid.to_text()).agents
    sc = load_scenario(grid)
    assert sc.agents == 2 and sc.starts == ((0, 2), (4, 2))
    assert load_scenario(grid, agents=1).agents == 1


def test_scen_coordinates_are_flipped_to_south_origin(tmp_path: Path):
    (tmp_path / "m.map").write_text(MOVINGAI)
    (tmp_path / "m.scen").write_text(SCEN)
    entries = parse_scen(SCEN)
    assert entries[0].start == (0, 3) and entries[0].goal == (3, 0)  # top-left -> north-west
    sc = load_scenario(tmp_path / "m.map", tmp_path / "m.scen", agents=2)
    assert sc.grid.obstacles == frozenset({(1, 2), (2, 2)})  # map row 2 = y 2 from the south
    assert sc.starts == ((0, 3), (3, 0)) and sc.goals == ((3, 0), (0, 3))
    assert load_scenario(tmp_path / "m.map", tmp_path / "m.scen", agents=1).agents == 1


def test_random_scenarios_are_seeded_distinct_and_solvable():
    grid = load_map("paper10")
    a = load_scenario(grid, "random", agents=6, seed=3)
    assert a == load_scenario(grid, "random:3", agents=6)
    assert a != load_scenario(grid, "random", agents=6, seed=4)
    assert len(set(a.starts)) == 6 and len(set(a.goals)) == 6
    plan = mapf.prioritized(a.grid, a.starts, a.goals)
    mapf.check_plan(a.grid, a.starts, a.goals, plan.paths)


@pytest.mark.parametrize(
    "scen, fragment",
    [
        ("version 2\n", "m.scen:1: expected the header"),
        ("version 1\n0\tm.map\t4\t4\t0\t0\t3\n", "m.scen:2: expected 9 fields"),
        ("version 1\n0\tm.map\t4\t4\t0\tx\t3\t3\t6\n", "m.scen:2: a number field"),
        ("version 1\n0\tm.map\t4\t4\t0\t9\t3\t3\t6\n", "m.scen:2: start (0, 9) lies outside"),
        ("version 1\n", "m.scen: no agents"),
        (SCEN + "0\tm.map\t4\t4\t1\t1\t0\t0\t6\n", "m.scen:4: start (1, 2) is on an obstacle"),
        (SCEN + "0\tm.map\t4\t4\t0\t0\t2\t0\t6\n", "m.scen:4: two drones start in (0, 3)"),
        ("version 1\n0\tm.map\t5\t5\t0\t0\t3\t3\t6\n", "outside the 4x4 grid"),
        ("version 1\n0\tm.map\t5\t5\t0\t1\t3\t3\t6\n", "m.scen:2: scenario is for a 5x5 map"),
    ],
)
def test_bad_scen_is_one_line_naming_file_and_line(tmp_path: Path, scen, fragment):
    (tmp_path / "m.map").write_text(MOVINGAI)
    (tmp_path / "m.scen").write_text(scen)
    with pytest.raises(ValueError) as err:
        load_scenario(tmp_path / "m.map", tmp_path / "m.scen")
    assert fragment in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "lines, fragment",
    [
        ("agent: 0,0 x", "m.txt:4: expected 'agent: sx,sy gx,gy'"),
        ("agent: 1,1 2,2", "m.txt:4: start (1, 1) is on an obstacle"),
        ("agent: 0,0 2,2\nagent: 0,0 0,2", "m.txt:5: two drones start in (0, 0)"),
        ("agent: 0,0 2,2\nagent: 2,0 2,2", "m.txt:5: two drones have the goal (2, 2)"),
        ("agent: 0,0 0,0", "m.txt:4: start and goal are the same cell"),
    ],
)
def test_bad_agent_lines(lines, fragment):
    with pytest.raises(ValueError) as err:
        parse_text("...\n.#.\n...\n" + lines + "\n", "m.txt")
    assert fragment in str(err.value)


def test_too_many_agents_asked():
    with pytest.raises(ValueError, match="names 1 drone"):
        load_scenario("paper10", agents=2)
    with pytest.raises(ValueError, match="needs the number of drones"):
        load_scenario("paper10", "random")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dronenav_mj", *args], capture_output=True, text=True
    )


def test_maps_show_scen_json(tmp_path: Path):
    (tmp_path / "m.map").write_text(MOVINGAI)
    (tmp_path / "m.scen").write_text(SCEN)
    proc = _cli(
        "maps",
        "show",
        str(tmp_path / "m.map"),
        "--scen",
        str(tmp_path / "m.scen"),
        "--agents",
        "2",
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    grid = load_map(tmp_path / "m.map", (0, 3), (3, 0))
    starts, goals = [(0, 3), (3, 0)], [(3, 0), (0, 3)]
    assert info["sum_of_costs"] == mapf.joint_optimum(grid, starts, goals)
    assert info["makespan"] == max(len(p) - 1 for p in info["paths"])
    mapf.check_plan(grid, starts, goals, [[tuple(c) for c in p] for p in info["paths"]])
    (tmp_path / "a.txt").write_text(AGENT_MAP)
    info = json.loads(_cli("maps", "show", str(tmp_path / "a.txt"), "--json").stdout)
    assert info["sum_of_costs"] == 11 and info["optimal"]
    proc = _cli("maps", "show", "open10", "--scen", str(tmp_path / "m.scen"))
    assert proc.returncode == 2 and "m.scen:2: scenario is for a 4x4 map" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
