"""`make_video` and `dronenav-mj video`: MP4/GIF files that read back with the frames written."""

import math
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest
from PIL import Image

import dronenav_mj  # noqa: F401
from dronenav_mj.cli import main
from dronenav_mj.video import GRID_ACTION_SECONDS, HOLD_SECONDS, make_video

TINY_TEXT = "..G\n.#.\nS..\n"  # A*: 4 moves from (0, 0) to (2, 2) around the pillar at (1, 1)


@pytest.fixture(scope="module")
def tiny_map(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("maps") / "tiny.txt"
    path.write_text(TINY_TEXT)
    return str(path)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, tiny_map) -> Path:
    from dronenav_mj.train import RunConfig, train_run

    out = tmp_path_factory.mktemp("runs") / "q"
    train_run(RunConfig(algo="qlearning", map=tiny_map, episodes=30, seed=0), out, progress=False)
    return out


def count_frames(path: Path) -> int:
    if path.suffix == ".gif":
        return len(iio.mimread(path))
    reader = iio.get_reader(path)
    try:
        return reader.count_frames()
    finally:
        reader.close()


def first_frame(path: Path) -> np.ndarray:
    reader = iio.get_reader(path)
    try:
        return reader.get_data(0)
    finally:
        reader.close()


def test_grid_mp4_has_one_frame_per_tick_of_the_timeline(tmp_path, tiny_map):
    fps = 8
    out = tmp_path / "astar.mp4"
    result = make_video(out, policy="astar", map_spec=tiny_map, size=(96, 64), fps=fps)
    per_action = round(GRID_ACTION_SECONDS * fps)
    hold = round(HOLD_SECONDS * fps)
    assert result["outcomes"] == ["success"]
    assert result["frames"] == 1 + 4 * per_action + hold
    assert count_frames(out) == result["frames"]
    frame = first_frame(out)
    assert frame.shape == (64, 96, 3) and frame.std() > 10
    assert [p.name for p in tmp_path.iterdir()] == ["astar.mp4"]  # no temp file left


def test_gif_reads_back_with_every_frame(tmp_path, tiny_map):
    out = tmp_path / "random.gif"
    result = make_video(
        out, policy="random", map_spec=tiny_map, size=(60, 40), fps=10, episodes=2, seed=3
    )
    assert len(result["outcomes"]) == 2
    assert set(result["outcomes"]) <= {"success", "collision", "timeout"}
    # a GIF keeps a run of identical frames (the outcome hold) as one longer frame
    assert 2 < count_frames(out) == result["stored_frames"] < result["frames"]
    frames = iio.mimread(out)
    assert frames[0].shape[:2] == (40, 60)
    with Image.open(out) as img:
        total_ms = 0
        for i in range(img.n_frames):
            img.seek(i)
            total_ms += img.info["duration"]
    assert total_ms == pytest.approx(1000 * result["frames"] / 10, abs=10)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_writer_finishes_frames_and_repeats_them(tmp_path, suffix):
    from dronenav_mj.video import VideoWriter

    base = np.zeros((32, 48, 3), dtype=np.uint8)
    with VideoWriter(tmp_path / f"v{suffix}", 10, 48, 32) as writer:
        writer.append(base, lambda f: f + 200, copies=3)
        writer.append(base)
    assert writer.frames == 4
    frames = iio.mimread(tmp_path / f"v{suffix}")
    shade = [int(np.asarray(f)[..., :3].mean()) for f in frames]
    assert shade[0] > 150 and shade[-1] < 30
    assert len(frames) == (4 if suffix == ".mp4" else 2)  # a GIF stores a run as one frame
    with pytest.raises(ValueError, match="expected \\(32, 48, 3\\) uint8"):
        with VideoWriter(tmp_path / f"w{suffix}", 10, 48, 32) as writer:
            writer.append(base, lambda f: f[:16])
            writer.append(base)
    assert not (tmp_path / f"w{suffix}").exists()


def test_physics_video_samples_the_flight_at_the_video_rate(tmp_path, tiny_map):
    fps = 10
    out = tmp_path / "flight.mp4"
    result = make_video(
        out, policy="astar", world="physics", map_spec=tiny_map, size=(64, 48), fps=fps
    )
    assert result["outcomes"] == ["success"] and result["camera"] == "overview"
    (sim_time,) = result["episode_seconds"]
    assert sim_time > 4 * 0.5  # four real flights, not four frames
    expected = 1 + math.floor(sim_time * fps + 1e-6) + round(HOLD_SECONDS * fps)
    assert result["frames"] == expected
    assert count_frames(out) == expected


def test_physics_chase_gif(tmp_path, tiny_map):
    out = tmp_path / "chase.gif"
    result = make_video(
        out,
        policy="astar",
        world="physics",
        map_spec=tiny_map,
        camera="chase",
        size=(48, 32),
        fps=5,
    )
    assert result["camera"] == "chase"
    assert count_frames(out) == result["stored_frames"] > 10


def test_run_directory_defaults_to_its_world_and_map(tmp_path, run_dir):
    out = tmp_path / "agent.mp4"
    result = make_video(out, run_dir=run_dir, size=(64, 64), fps=4)
    assert result["world"] == "grid" and len(result["outcomes"]) == 1
    assert count_frames(out) == result["frames"]


def test_cli_video_writes_the_file_and_reports_it(tmp_path, tiny_map, capsys):
    out = tmp_path / "cli.mp4"
    code = main(
        ["video", "--policy", "astar", "--map", tiny_map, "--out", str(out), "--size", "64x48"]
        + ["--fps", "4", "--no-progress"]
    )
    assert code == 0
    assert "success" in capsys.readouterr().out
    assert count_frames(out) > 4


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"policy": "astar", "size": (65, 48)}, "even"),
        ({"policy": "astar", "fps": 500}, "fps"),
        ({"policy": "astar", "fps": 60, "out": "bad.gif"}, "GIF"),
        ({}, "either"),
        ({"policy": "astar", "run_dir": "x"}, "either"),
        ({"policy": "astar", "world": "physics", "camera": "nope"}, "camera"),
        ({"run_dir": "does-not-exist"}, "not found"),
    ],
)
def test_bad_requests_are_clear_errors_and_leave_no_file(tmp_path, tiny_map, kwargs, message):
    kwargs = {"map_spec": tiny_map, "size": (64, 48), "fps": 4, **kwargs}
    if "run_dir" in kwargs:
        kwargs["run_dir"] = tmp_path / kwargs["run_dir"]
    out = tmp_path / kwargs.pop("out", "bad.mp4")
    with pytest.raises(ValueError, match=message):
        make_video(out, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_cli_bad_suffix_is_exit_code_2(tmp_path, capsys):
    code = main(["video", "--policy", "astar", "--out", str(tmp_path / "v.avi")])
    assert code == 2 and "mp4" in capsys.readouterr().err
