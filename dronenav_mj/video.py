"""Videos: greedy episodes of an agent (or the A* oracle, or a random policy) as MP4 or GIF.

Videos show the real timeline of an episode. In the physics world a frame is rendered every
1/fps of simulated time from inside a grid action (through the env's per-tick hook); in the grid
world each action is drawn as a fixed number of frames with the drone interpolated between cells.
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import threading
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.evaluate import rollout
from dronenav_mj.maps import Cell
from dronenav_mj.render import (
    FrameStream,
    action_positions,
    draw_overlay,
    fit_frame,
    grid_cell_pixels,
    grid_frame,
    import_mujoco,
    shown_action,
)

GRID_ACTION_SECONDS = 0.25
"""Video time one grid-world action takes (the grid env's render_fps is 4)."""
MAX_FPS = 100
"""The controller ticks at 100 Hz, so no video can sample the flight faster."""
Finish = Callable[[np.ndarray], np.ndarray]
"""A last touch on a frame before it is stored (a text overlay), run in the writer thread."""
MAX_GIF_FPS = 50
"""GIF delays are whole centiseconds, and viewers slow down delays under 2 cs."""
TRAIL_STEP = 0.02
"""A new trail point every this many metres flown."""
HOLD_SECONDS = 0.5
"""How long a video holds an episode's last frame, its outcome shown."""
RECORD_SKYBOX = False
"""Physics videos leave the sky black: on llvmpipe the skybox costs about a fifth of a frame."""
X264_PRESET = "veryfast"
"""libx264's speed preset for MP4 files."""


class TickSampler:
    """A per-tick hook for QuadNavEnv that calls `on_frame(t)` every 1/fps of simulated time."""

    def __init__(self, data: Any, fps: float, on_frame: Callable[[float], None]) -> None:
        self.data = data
        self.period = 1.0 / float(fps)
        self.on_frame = on_frame
        self.t0 = float(data.time)
        self.next_t = self.period
        self.frames = 0

    def restart(self) -> None:
        """Start a new timeline at the current sim time (after a reset)."""
        self.t0 = float(self.data.time)
        self.next_t = self.period
        self.frames = 0

    @property
    def elapsed(self) -> float:
        """Simulated seconds since the timeline started."""
        return float(self.data.time) - self.t0

    def __call__(self, *args: Any, **kwargs: Any) -> None:
        # 1e-9: sim time is a sum of 0.002 s steps and drifts below exact multiples
        while self.elapsed + 1e-9 >= self.next_t:
            self.on_frame(self.next_t)
            self.frames += 1
            self.next_t += self.period


# ---------------------------------------------------------------- video files


class VideoWriter:
    """Frames to an H.264 MP4 (yuv420p) or a GIF, through a temp file renamed into place.

    A GIF stores a run of identical frames as one frame shown for their summed duration (every
    GIF encoder does), so `stored_frames` can be below `frames`; the timeline is unchanged.
    MP4 frames are finished (`append`'s `finish`, e.g. a text overlay) and handed to ffmpeg in a
    writer thread, at most `QUEUE_FRAMES` frames behind, while the caller renders the next ones:
    PIL, the pipe write and ffmpeg's encoding run beside MuJoCo's rendering.
    """

    QUEUE_FRAMES = 32

    def __init__(self, path: str | Path, fps: int, width: int, height: int) -> None:
        self.path = Path(path)
        self.kind = self.path.suffix.lower().lstrip(".")
        check_video_args(self.path, fps, (width, height))
        self.fps, self.width, self.height = int(fps), int(width), int(height)
        parent = self.path.parent if str(self.path.parent) else Path(".")
        parent.mkdir(parents=True, exist_ok=True)
        self.tmp = parent / f".{self.path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.{self.kind}"
        self.frames = 0
        self.stored_frames = 0
        self._gif: list[Any] = []
        self._writer: Any = None
        self._queue: queue.Queue[tuple[np.ndarray, Finish | None, int] | None] = queue.Queue(
            self.QUEUE_FRAMES
        )
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        if self.kind == "mp4":
            import imageio.v2 as iio

            try:
                self._writer = iio.get_writer(
                    self.tmp,
                    format="FFMPEG",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=2,
                    ffmpeg_log_level="error",
                    output_params=["-preset", X264_PRESET],
                )
            except BaseException:
                self.tmp.unlink(missing_ok=True)
                raise
            self._thread = threading.Thread(target=self._encode, name="video-writer", daemon=True)
            self._thread.start()

    def _encode(self) -> None:
        """The writer thread: frames from the queue, finished, into ffmpeg until None."""
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    frame, finish, copies = item
                    frame = self._finished(frame, finish)
                    for _ in range(copies):
                        self._writer.append_data(frame)
                except BaseException as exc:  # reported by the next append or close
                    self._error = exc

    def _finished(self, frame: np.ndarray, finish: Finish | None) -> np.ndarray:
        """`finish(frame)`, checked to be a frame of this video."""
        if finish is not None:
            frame = finish(frame)
            self._check(frame)
        return frame

    def _check(self, frame: np.ndarray) -> None:
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame of shape {frame.shape} {frame.dtype}, "
                f"expected ({self.height}, {self.width}, 3) uint8"
            )

    def _join(self) -> None:
        """Wait for the writer thread to encode what is queued; re-raise its error."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def append(
        self,
        frame: np.ndarray,
        finish: Finish | None = None,
        copies: int = 1,
        owned: bool = False,
    ) -> None:
        """Add a (height, width, 3) uint8 frame `copies` times, as `finish(frame)` if given.

        `finish` returns the frame to store (the same shape) and runs in the writer thread for
        an MP4; `owned=True` hands `frame` over (the caller will not change it), saving a copy.
        """
        self._check(frame)
        if self._error is not None:
            self._join()
        if self._writer is not None:
            self._queue.put((frame if owned else frame.copy(), finish, copies))
        else:
            from PIL import Image

            # palette images now (as the GIF encoder would make them): a third of the memory
            shown = Image.fromarray(self._finished(frame, finish))
            self._gif.extend([shown.convert("P", palette=Image.Palette.ADAPTIVE)] * copies)
        self.frames += copies

    def _gif_durations(self) -> list[int]:
        # GIF delays are whole centiseconds: round the frame ends, not each frame, so no drift
        ends = [round((i + 1) * 100 / self.fps) * 10 for i in range(self.frames)]
        return [e - s for s, e in zip([0, *ends[:-1]], ends)]

    def close(self) -> None:
        """Finish the file and move it to its final path."""
        if self.frames == 0:
            self.abort()
            raise ValueError(f"{self.path}: no frames to write")
        try:
            if self._writer is not None:
                self._join()
                self._writer.close()
                self._writer = None
                self.stored_frames = self.frames
            else:
                from PIL import Image

                first, *rest = self._gif
                first.save(
                    self.tmp,
                    format="GIF",
                    save_all=True,
                    append_images=rest,
                    duration=self._gif_durations(),
                    loop=0,
                )
                self._gif = []
                with Image.open(self.tmp) as img:
                    self.stored_frames = int(getattr(img, "n_frames", 1))
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        """Drop the partial file."""
        try:
            self._join()
        except BaseException:
            pass
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:
                pass
            self._writer = None
        self._gif = []
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def check_video_args(out: Path, fps: int, size: tuple[int, int]) -> None:
    """ValueError for an unusable output name, frame rate or frame size."""
    kind = out.suffix.lower()
    if kind not in (".mp4", ".gif"):
        raise ValueError(f"{out}: output must end in .mp4 or .gif")
    if out.is_dir():
        raise ValueError(f"{out}: is a directory")
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or not 1 <= fps <= MAX_FPS:
        raise ValueError(f"fps must be an integer in 1..{MAX_FPS}, got {fps!r}")
    w, h = size
    if w < 16 or h < 16:
        raise ValueError(f"size {w}x{h} too small (at least 16x16)")
    if kind == ".mp4" and (w % 2 or h % 2):
        raise ValueError(f"size {w}x{h}: MP4 (yuv420p) needs an even width and height")
    if kind == ".gif" and fps > MAX_GIF_FPS:
        raise ValueError(f"fps {fps}: a GIF plays at most {MAX_GIF_FPS} fps (use .mp4)")


# ---------------------------------------------------------------- make_video


class _Film:
    """Writes frames with the episode's state (step, action, reward, outcome) drawn on them."""

    def __init__(
        self, writer: VideoWriter, label: str, episodes: int, hold: int, panel_x: int
    ) -> None:
        self.writer, self.label, self.episodes = writer, label, episodes
        self.hold, self.panel_x = hold, panel_x
        self.begin(0)

    def begin(self, episode: int) -> None:
        """Reset the overlay for a new episode."""
        self.episode, self.step, self.action = episode, 0, "-"
        self.reward: float | None = None
        self.ret = 0.0
        self.status = "start"

    def reward_in(self, reward: float) -> None:
        """Show the reward of the step just finished."""
        self.reward = float(reward)
        self.ret += float(reward)

    def lines(self, t: float) -> list[str]:
        """The overlay text at episode time t."""
        reward = "-" if self.reward is None else f"{self.reward:+.2f}"
        return [
            self.label,
            f"ep {self.episode + 1}/{self.episodes}  t {t:.2f}s",
            f"step {self.step}  {self.action}",
            f"reward {reward}",
            f"return {self.ret:+.2f}",
            self.status,
        ]

    def emit(self, frame: np.ndarray, t: float, copies: int = 1) -> None:
        """Append a frame of our own (`copies` times) with the overlay, drawn by the writer."""
        self.deliver(t, copies)(frame)

    def deliver(self, t: float, copies: int = 1) -> Callable[[np.ndarray], None]:
        """What appends a frame rendered later with the overlay of now (episode time t)."""
        lines, origin = self.lines(t), (self.panel_x, 0)

        def append(frame: np.ndarray) -> None:
            self.writer.append(
                frame, lambda f: draw_overlay(f, lines, origin), copies=copies, owned=True
            )

        return append


class _GridView:
    """Top-down frames of GridNavEnv: the map left-aligned, the text panel in the margin."""

    def __init__(self, env: Any, film: _Film, fps: int, width: int, height: int) -> None:
        self.base, self.film, self.fps = env.unwrapped, film, fps
        self.width, self.height = width, height
        self.cell_px = grid_cell_pixels(self.base.grid, width, height)
        map_w = self.cell_px * self.base.grid.size
        self.align = "left" if width - map_w >= width // 5 else "center"
        film.panel_x = map_w if self.align == "left" else 0
        self.per_action = max(1, round(GRID_ACTION_SECONDS * fps))
        self.trail: list[Cell] = []
        self.xy: tuple[float, float] | None = None
        self.movers: list[tuple[float, float]] = []
        self.t = 0.0

    def picture(self) -> np.ndarray:
        b = self.base
        img = grid_frame(b.grid, b.cell, b.goal, self.trail, self.cell_px, self.xy, self.movers)
        return fit_frame(img, self.width, self.height, self.align)

    def start(self) -> None:
        self.trail, self.xy, self.t = [self.base.cell], None, 0.0
        self.movers = [(float(x), float(y)) for x, y in self.base.grid.movers_at(0)]
        self.film.emit(self.picture(), 0.0)

    def stepped(self, before: Cell, action: int, reward: float, info: dict[str, Any]) -> None:
        outcome = info.get("outcome", "move")
        action = shown_action(before, action, outcome, info)
        path = action_positions(before, action, outcome, self.per_action)
        grid, t = self.base.grid, self.base._steps
        now = np.array(grid.movers_at(t - 1), dtype=float).reshape(-1, 2)
        then = np.array(grid.movers_at(t), dtype=float).reshape(-1, 2)
        for k, xy in enumerate(path):
            s = (k + 1) / len(path)
            self.movers = [(float(x), float(y)) for x, y in now + s * (then - now)]
            if k == len(path) - 1:
                self.film.reward_in(reward)
                if outcome != "collision":
                    self.trail.append(tuple(info["cell"]))
            self.xy = None if k == len(path) - 1 and outcome != "collision" else xy
            self.t += 1.0 / self.fps
            self.film.emit(self.picture(), self.t)

    def last(self) -> np.ndarray:
        return self.picture()

    def close(self) -> None:
        pass


class _PhysicsView:
    """MuJoCo frames of QuadNavEnv, sampled every 1/fps of sim time through its tick hook.

    The frames are drawn on a render thread (`FrameStream`) while the flight goes on; the last
    frame of an episode waits for all before it.
    """

    def __init__(
        self, env: Any, film: _Film, fps: int, width: int, height: int, camera: str
    ) -> None:
        self.base, self.film = env.unwrapped, film
        if not hasattr(self.base, "on_tick"):
            raise ValueError("this physics env offers no per-tick hook to sample frames from")
        self.stream = FrameStream(
            self.base.model, self.base.data, width, height, camera, skybox=RECORD_SKYBOX
        )
        self._queued = False
        self.sampler = TickSampler(self.base.data, fps, self._sample)
        self._previous = self.base.on_tick
        self.base.on_tick = self.sampler
        self.trail: list[tuple[float, float, float]] = []

    def _trail_now(self) -> list[tuple[float, float, float]]:
        p = self.base.data.xpos[self.base.scene.drone_body]
        point = (float(p[0]), float(p[1]), float(p[2]))
        if not self.trail or math.dist(point, self.trail[-1]) > TRAIL_STEP:
            self.trail.append(point)
        return [*self.trail, point]

    def _picture(self) -> np.ndarray:
        self._queued = False
        return self.stream.render(trail=self._trail_now())

    def _sample(self, t: float) -> None:
        self._queued = True
        self.stream.submit(self.film.deliver(t), trail=self._trail_now())

    @property
    def t(self) -> float:
        return self.sampler.elapsed

    def start(self) -> None:
        self.sampler.restart()
        self.trail = []
        self.film.emit(self._picture(), 0.0)

    def stepped(self, before: Cell, action: int, reward: float, info: dict[str, Any]) -> None:
        self.film.reward_in(reward)

    def last(self) -> np.ndarray:
        return self._picture()

    def close(self) -> None:
        self.base.on_tick = self._previous
        self.stream.close(wait=not self._queued)  # frames still queued: the video was dropped


def _resolve(
    run_dir: Path | None,
    policy: str | None,
    world: str | None,
    map_spec: Any,
    start: Cell | None,
    goal: Cell | None,
    seed: int,
    env_kwargs: dict[str, Any],
) -> tuple[Any, Callable[..., int], str, str]:
    """(env, policy function, label, world) for a run directory or a named policy."""
    from dronenav_mj.evaluate import agent_policy, astar_policy, random_policy
    from dronenav_mj.train import env_from_config, load_run_config, make_env

    if (run_dir is None) == (policy is None):
        raise ValueError("give either a run directory or a policy (astar or random)")
    if world is not None and world not in ("grid", "physics"):
        raise ValueError(f"unknown world {world!r} (choose from grid, physics)")
    if run_dir is not None:
        from dronenav_mj.agents.registry import load_agent

        cfg = load_run_config(run_dir)
        if not (run_dir / "agent.pt").is_file():
            raise ValueError(f"{run_dir / 'agent.pt'}: missing (the run has no saved agent)")
        agent = load_agent(run_dir / "agent.pt")
        world = world or cfg.world
        overrides: dict[str, Any] = {}
        if map_spec is not None:
            overrides.update(map=map_spec, start=start, goal=goal)
        elif start is not None or goal is not None:
            overrides.update(start=start or cfg.start, goal=goal or cfg.goal)
        cfg = dataclasses.replace(cfg, env={**cfg.env, **env_kwargs})
        env = env_from_config(cfg, world=world, **overrides)
        if env.observation_space.shape[0] != agent.spec.obs_dim:
            env.close()
            raise ValueError(
                f"agent expects observations of size {agent.spec.obs_dim}, env gives "
                f"{env.observation_space.shape[0]}"
            )
        return env, agent_policy(agent), cfg.algo, world
    if policy not in ("astar", "random"):
        raise ValueError(f"unknown policy {policy!r} (choose from astar, random)")
    world = world or "grid"
    env = make_env(world, map_spec or "paper10", start=start, goal=goal, env_kwargs=env_kwargs)
    fn = astar_policy(env) if policy == "astar" else random_policy(seed)
    return env, fn, policy, world


def make_video(
    out: str | Path,
    run_dir: str | Path | None = None,
    policy: str | None = None,
    world: str | None = None,
    map_spec: Any = None,
    start: Cell | None = None,
    goal: Cell | None = None,
    camera: str = "overview",
    size: tuple[int, int] = (640, 480),
    episodes: int = 1,
    seed: int = 0,
    fps: int = 30,
    progress: bool = False,
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Record greedy episodes of a run's agent, the A* oracle or a random policy to MP4 or GIF.

    `max_steps` cuts each episode after that many grid actions (outcome "cut"); `env_kwargs`
    (`--set` env keys such as airframe) override the run's or the default env's."""
    from tqdm import tqdm

    from dronenav_mj.mdp import action_names

    out = Path(out)
    width, height = int(size[0]), int(size[1])
    check_video_args(out, fps, (width, height))
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if world == "physics":
        import_mujoco()
    run_path = Path(run_dir) if run_dir is not None else None
    env, act, label, world = _resolve(
        run_path, policy, world, map_spec, start, goal, seed, env_kwargs or {}
    )
    hold = max(1, round(HOLD_SECONDS * fps))
    outcomes: list[str] = []
    times: list[float] = []
    view: _GridView | _PhysicsView | None = None
    try:
        with VideoWriter(out, fps, width, height) as writer:
            film = _Film(writer, label, episodes, hold, 0)
            if world == "physics":
                view = _PhysicsView(env, film, fps, width, height, camera)
            else:
                view = _GridView(env, film, fps, width, height)
            base = env.unwrapped
            names = action_names(base.grid)
            with tqdm(total=episodes, disable=not progress, desc="video", unit="ep") as bar:
                shown = view

                def started(obs: np.ndarray, info: dict[str, Any]) -> None:
                    shown.start()
                    film.status = "flying"

                def acting(before: Cell, action: int) -> None:
                    film.step += 1
                    film.action = names[action]

                def stepped(before: Cell, action: int, reward: float, info: dict) -> None:
                    shown.stepped(before, action, reward, info)
                    bar.set_postfix(step=film.step, frames=writer.frames)

                for ep in range(episodes):
                    film.begin(ep)
                    result = rollout(
                        env,
                        lambda obs, info: int(act(obs, info)),
                        seed=seed if ep == 0 else None,
                        max_steps=max_steps,
                        on_reset=started,
                        on_action=acting,
                        on_step=stepped,
                    )
                    outcomes.append(result["outcome"])
                    times.append(view.t)
                    film.status = outcomes[-1]
                    film.emit(view.last(), view.t, copies=hold)
                    bar.update(1)
            frames = writer.frames
        stored = writer.stored_frames
    finally:
        if view is not None:
            view.close()
        env.close()
    return {
        "frames": frames,
        "stored_frames": stored,
        "outcomes": outcomes,
        "episode_seconds": times,
        "world": world,
        "fps": fps,
        "seconds": frames / fps,
        "size": [width, height],
        "camera": camera if world == "physics" else "top-down",
        "path": str(out),
    }
