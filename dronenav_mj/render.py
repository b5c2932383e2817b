"""Frames and videos: the grid world's top-down picture, MuJoCo offscreen frames, MP4/GIF files.

Videos show the real timeline of an episode. In the physics world a frame is rendered every
1/fps of simulated time from inside a grid action (through the env's per-tick hook); in the grid
world each action is drawn as a fixed number of frames with the drone interpolated between cells.
"""

from __future__ import annotations

import math
import os
import queue
import sys
import threading
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.maps import Cell, GridMap

FREE_RGB = (236, 236, 232)
GRID_RGB = (200, 200, 196)
PILLAR_RGB = (70, 70, 80)
GOAL_RGB = (60, 180, 75)
START_RGB = (250, 210, 120)
TRAIL_RGB = (120, 160, 230)
DRONE_RGB = (220, 50, 50)
MOVER_RGB = (230, 140, 30)
TRAIL_RGBA = np.array([1.0, 0.85, 0.2, 1.0], dtype=np.float32)
TRAIL_WIDTH = 3.0
"""Width in pixels of the flown trail drawn into MuJoCo frames."""
BACKGROUND_RGB = (40, 42, 48)

GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"
GRID_ACTION_SECONDS = 0.25
"""Video time one grid-world action takes (the grid env's render_fps is 4)."""
MAX_FPS = 100
"""The controller ticks at 100 Hz, so no video can sample the flight faster."""
MAX_GIF_FPS = 50
"""GIF delays are whole centiseconds, and viewers slow down delays under 2 cs."""
TRAIL_STEP = 0.02
"""A new trail point every this many metres flown."""
HOLD_SECONDS = 0.5
"""How long a video holds an episode's last frame, its outcome shown."""


class RenderUnavailableError(RuntimeError, ValueError):
    """No OpenGL context for offscreen rendering; the message says what to install or set."""


def gl_help(cause: BaseException | str) -> str:
    """One-line explanation of a failed GL context: the cause, the packages and MUJOCO_GL values."""
    gl = os.environ.get("MUJOCO_GL", "<unset>")
    text = " ".join(str(cause).split()) or type(cause).__name__
    if len(text) > 160:
        text = text[:157] + "..."
    # mujoco picks its GL backend when it is first imported, from MUJOCO_GL as it was then
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    chosen = getattr(ctx, "_MUJOCO_GL", None)
    if chosen is not None and chosen != gl.lower().strip():
        text += (
            f"; mujoco was imported with MUJOCO_GL={chosen or '<unset>'}: import dronenav_mj "
            "before mujoco or export MUJOCO_GL"
        )
    return (
        f"cannot create an OpenGL context for offscreen rendering (MUJOCO_GL={gl}: {text}); "
        f"install the Debian packages {GL_PACKAGES} and set MUJOCO_GL=egl "
        f"(or MUJOCO_GL=osmesa with libosmesa6)"
    )


def import_mujoco() -> Any:
    """`import mujoco`, with a failing GL backend (MUJOCO_GL) turned into RenderUnavailableError."""
    try:
        import mujoco
    except ModuleNotFoundError as exc:
        if exc.name == "mujoco":
            raise
        raise RenderUnavailableError(gl_help(exc)) from exc
    except (ImportError, AttributeError, RuntimeError, OSError) as exc:
        raise RenderUnavailableError(gl_help(exc)) from exc
    return mujoco


# ---------------------------------------------------------------- grid world pictures


def grid_frame(
    grid: GridMap,
    cell: Cell,
    goal: Cell,
    trail: Sequence[Cell] = (),
    cell_pixels: int = 32,
    drone_xy: tuple[float, float] | None = None,
    movers: Sequence[tuple[float, float]] = (),
) -> np.ndarray:
    """Top-down RGB image (north up): cells, pillars, movers (cell units), goal, trail, drone."""
    n, p = grid.size, cell_pixels
    img = np.empty((n * p, n * p, 3), dtype=np.uint8)
    img[:] = FREE_RGB

    def box(c: Cell, rgb: tuple[int, int, int], inset: int = 0) -> None:
        x, y = c
        r0 = (n - 1 - y) * p + inset
        c0 = x * p + inset
        img[r0 : r0 + p - 2 * inset, c0 : c0 + p - 2 * inset] = rgb

    for c in trail:
        if grid.in_bounds(c) and c not in grid.obstacles:
            box(c, TRAIL_RGB, p // 4)
    box(grid.start, START_RGB, p // 3)
    box(goal, GOAL_RGB, 2)
    yy, xx = np.mgrid[0:p, 0:p]
    disc = (xx - (p - 1) / 2) ** 2 + (yy - (p - 1) / 2) ** 2 <= (0.3 * p) ** 2
    for x, y in grid.obstacles:
        r0, c0 = (n - 1 - y) * p, x * p
        img[r0 : r0 + p, c0 : c0 + p][disc] = PILLAR_RGB
    img[::p, :] = GRID_RGB
    img[:, ::p] = GRID_RGB
    yy, xx = np.mgrid[0 : n * p, 0 : n * p]
    for mx, my in movers:
        mcx, mcy = (mx + 0.5) * p, (n - 1 - my + 0.5) * p
        img[(xx - mcx) ** 2 + (yy - mcy) ** 2 <= (0.3 * p) ** 2] = MOVER_RGB
    dx, dy = drone_xy if drone_xy is not None else (float(cell[0]), float(cell[1]))
    cx = (dx + 0.5) * p
    cy = (n - 1 - dy + 0.5) * p
    img[(xx - cx) ** 2 + (yy - cy) ** 2 <= (0.22 * p) ** 2] = DRONE_RGB
    return img


def action_positions(
    before: Cell, action: int, outcome: str, frames: int
) -> list[tuple[float, float]]:
    """The drone's (x, y) in cell units on each of `frames` frames of one grid action.

    A move glides to the next cell, an off-grid move bumps the fence and comes back, a
    collision stops at the pillar's surface.
    """
    from dronenav_mj.mdp import HOVER, MOVES

    dx, dy = MOVES[action] if action != HOVER else (0, 0)
    out = []
    for k in range(1, frames + 1):
        s = k / frames
        if outcome == "off_grid":
            s = 0.3 * (1.0 - abs(2.0 * s - 1.0))
        elif outcome == "collision":
            s *= 0.45
        out.append((before[0] + dx * s, before[1] + dy * s))
    return out


def shown_action(before: Cell, action: int, outcome: str, info: dict[str, Any]) -> int:
    """The move a frame shows: the executed one (a slip's, read off the new cell) or hover."""
    from dronenav_mj.mdp import HOVER, MOVES

    if not info.get("slipped"):
        return action
    cell = tuple(info.get("cell", before))
    delta = (cell[0] - before[0], cell[1] - before[1])
    return MOVES.index(delta) if delta in MOVES else HOVER


def fit_frame(img: np.ndarray, width: int, height: int, align: str = "center") -> np.ndarray:
    """`img` on a width×height canvas, centred or left-aligned (cropped where it is larger)."""
    canvas = np.empty((height, width, 3), dtype=np.uint8)
    canvas[:] = BACKGROUND_RGB
    h, w = img.shape[:2]
    sy, sx = max(0, (h - height) // 2), max(0, (w - width) // 2)
    img = img[sy : sy + height, sx : sx + width]
    h, w = img.shape[:2]
    oy = (height - h) // 2
    ox = 0 if align == "left" else (width - w) // 2
    canvas[oy : oy + h, ox : ox + w] = img
    return canvas


def grid_cell_pixels(grid: GridMap, width: int, height: int) -> int:
    """The largest cell size in pixels at which the whole map fits width×height."""
    p = min(width, height) // grid.size
    if p < 2:
        raise ValueError(
            f"a {width}x{height} frame is too small for a {grid.size}x{grid.size} map "
            f"(needs at least {2 * grid.size} pixels per side)"
        )
    return p


# ---------------------------------------------------------------- text overlay


def draw_overlay(
    frame: np.ndarray, lines: Sequence[str], origin: tuple[int, int] = (0, 0)
) -> np.ndarray:
    """A copy of `frame` with `lines` of text on a translucent dark box at `origin` (x, y)."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    size = max(9, min(h, w) // 28)
    font = ImageFont.load_default(size=size)
    img = Image.fromarray(np.ascontiguousarray(frame)).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    pad, gap = max(3, size // 3), max(1, size // 5)
    widths = [draw.textlength(line, font=font) for line in lines]
    box_w = int(max(widths, default=0)) + 2 * pad
    box_h = len(lines) * (size + gap) - gap + 2 * pad
    x0, y0 = origin
    draw.rectangle([x0, y0, x0 + box_w, y0 + box_h], fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        draw.text(
            (x0 + pad, y0 + pad + i * (size + gap)), line, font=font, fill=(255, 255, 255, 255)
        )
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))


# ---------------------------------------------------------------- MuJoCo frames


class MujocoFrames:
    """Offscreen RGB frames of a MuJoCo model through `mujoco.Renderer`, shadows/reflections off.

    Shadows and reflections are set per frame (they halve the frame rate on Mesa's llvmpipe).
    """

    def __init__(
        self,
        model: Any,
        data: Any,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
        shadows: bool = False,
        reflections: bool = False,
        samples: int | None = 0,
    ) -> None:
        """`samples`: multisample anti-aliasing, off by default (it costs ~3× on llvmpipe);
        None uses the model's visual/quality offsamples."""
        mujoco = import_mujoco()

        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.model, self.data = model, data
        self.width, self.height = int(width), int(height)
        self.shadows, self.reflections = bool(shadows), bool(reflections)
        self.camera = self._camera_id(camera)
        self.camera_name = camera
        # The GL context's offscreen buffer is sized from model.vis when it is made; one of
        # exactly the frame size renders faster on llvmpipe (the multisample resolve covers the
        # whole buffer), so set it for the construction only and leave the model as it was.
        vis, quality = model.vis.global_, model.vis.quality
        saved = (int(vis.offwidth), int(vis.offheight), int(quality.offsamples))
        vis.offwidth, vis.offheight = self.width, self.height
        if samples is not None:
            quality.offsamples = int(samples)
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width)
        except Exception as exc:
            raise RenderUnavailableError(gl_help(exc)) from exc
        finally:
            vis.offwidth, vis.offheight, quality.offsamples = saved
        self._mjtRndFlag = mujoco.mjtRndFlag

    @property
    def cameras(self) -> list[str]:
        """Names of the model's cameras."""
        import mujoco

        return [
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i)
            for i in range(self.model.ncam)
        ]

    def _camera_id(self, camera: str | int) -> int:
        import mujoco

        if isinstance(camera, (int, np.integer)) and not isinstance(camera, bool):
            if -1 <= camera < self.model.ncam:
                return int(camera)
        elif isinstance(camera, str):
            cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cid >= 0:
                return int(cid)
        known = ", ".join(self.cameras) or "none"
        raise ValueError(f"unknown camera {camera!r} (this scene has: {known})")

    def render(
        self, camera: str | int | None = None, trail: Sequence[Sequence[float]] = ()
    ) -> np.ndarray:
        """An (height, width, 3) uint8 frame of the current `data`; `trail`: world points to join."""
        cid = self.camera if camera is None else self._camera_id(camera)
        r = self._renderer
        r.update_scene(self.data, camera=cid)
        r.scene.flags[self._mjtRndFlag.mjRND_SHADOW] = self.shadows
        r.scene.flags[self._mjtRndFlag.mjRND_REFLECTION] = self.reflections
        if len(trail) > 1:
            self._draw_trail(r.scene, trail)
        return r.render()

    def _draw_trail(self, scene: Any, points: Sequence[Sequence[float]]) -> None:
        import mujoco

        zero3, eye9 = np.zeros(3), np.eye(3).ravel()
        pts = np.asarray(points, dtype=np.float64)
        for p0, p1 in zip(pts[:-1], pts[1:]):
            if scene.ngeom >= scene.maxgeom:
                break
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zero3, zero3, eye9, TRAIL_RGBA)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, TRAIL_WIDTH, p0, p1)
            scene.ngeom += 1

    def close(self) -> None:
        """Free the GL context."""
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def world_to_pixel(
    model: Any, data: Any, camera: str | int, point: Sequence[float], width: int, height: int
) -> tuple[float, float, float]:
    """(column, row, depth) of a world point in a camera's width×height image (after mj_forward)."""
    import mujoco

    cid = camera
    if isinstance(camera, str):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            raise ValueError(f"unknown camera {camera!r}")
    rot = np.asarray(data.cam_xmat[cid]).reshape(3, 3)
    rel = rot.T @ (np.asarray(point, dtype=np.float64) - data.cam_xpos[cid])
    depth = -rel[2]  # a MuJoCo camera looks along its -z axis, y up
    f = 0.5 * height / np.tan(np.radians(model.cam_fovy[cid]) / 2.0)
    return 0.5 * width + f * rel[0] / depth, 0.5 * height - f * rel[1] / depth, float(depth)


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
    MP4 frames are encoded in a writer thread (ffmpeg runs while the caller renders the next
    frames; the pipe write releases the GIL), at most `QUEUE_FRAMES` frames behind.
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
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(self.QUEUE_FRAMES)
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
                    output_params=["-preset", "veryfast"],
                )
            except BaseException:
                self.tmp.unlink(missing_ok=True)
                raise
            self._thread = threading.Thread(target=self._encode, name="video-writer", daemon=True)
            self._thread.start()

    def _encode(self) -> None:
        """The writer thread: frames from the queue into ffmpeg until None."""
        while True:
            frame = self._queue.get()
            if frame is None:
                return
            if self._error is None:
                try:
                    self._writer.append_data(frame)
                except BaseException as exc:  # reported by the next append or close
                    self._error = exc

    def _join(self) -> None:
        """Wait for the writer thread to encode what is queued; re-raise its error."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def append(self, frame: np.ndarray) -> None:
        """Add one (height, width, 3) uint8 frame."""
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame of shape {frame.shape} {frame.dtype}, "
                f"expected ({self.height}, {self.width}, 3) uint8"
            )
        if self._error is not None:
            self._join()
        if self._writer is not None:
            self._queue.put(frame.copy())  # the renderer reuses its buffer
        else:
            from PIL import Image

            # palette images now (as the GIF encoder would make them): a third of the memory
            self._gif.append(Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE))
        self.frames += 1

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


def episode_outcome(info: dict[str, Any], truncated: bool) -> str:
    """success, collision, unstable or timeout from an episode's last step."""
    if info.get("is_success"):
        return "success"
    if info.get("collision"):
        return "collision"
    if info.get("unstable"):
        return "unstable"
    return "timeout" if truncated else "running"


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
        """Append a frame (`copies` times) with the overlay."""
        shown = draw_overlay(frame, self.lines(t), (self.panel_x, 0))
        for _ in range(copies):
            self.writer.append(shown)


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
    """MuJoCo frames of QuadNavEnv, sampled every 1/fps of sim time through its tick hook."""

    def __init__(
        self, env: Any, film: _Film, fps: int, width: int, height: int, camera: str
    ) -> None:
        self.base, self.film = env.unwrapped, film
        if not hasattr(self.base, "_tick_hook"):
            raise ValueError("this physics env offers no per-tick hook to sample frames from")
        self.frames = MujocoFrames(self.base.model, self.base.data, width, height, camera)
        self.sampler = TickSampler(self.base.data, fps, self._sample)
        self._previous = self.base._tick_hook
        self.base._tick_hook = self.sampler
        self.trail: list[tuple[float, float, float]] = []

    def _picture(self) -> np.ndarray:
        p = self.base.data.xpos[self.base.scene.drone_body]
        point = (float(p[0]), float(p[1]), float(p[2]))
        if not self.trail or math.dist(point, self.trail[-1]) > TRAIL_STEP:
            self.trail.append(point)
        return self.frames.render(trail=[*self.trail, point])

    def _sample(self, t: float) -> None:
        self.film.emit(self._picture(), t)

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
        self.base._tick_hook = self._previous
        self.frames.close()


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
        cfg.env = {**cfg.env, **env_kwargs}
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

    from dronenav_mj.mdp import ACTION_NAMES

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
            with tqdm(total=episodes, disable=not progress, desc="video", unit="ep") as bar:
                for ep in range(episodes):
                    obs, info = env.reset(seed=seed if ep == 0 else None)
                    film.begin(ep)
                    view.start()
                    film.status = "flying"
                    terminated = truncated = False
                    while not (terminated or truncated):
                        if max_steps is not None and film.step >= max_steps:
                            break
                        action = int(act(obs, info))
                        before = base.cell
                        film.step += 1
                        film.action = ACTION_NAMES[action]
                        obs, reward, terminated, truncated, info = env.step(action)
                        view.stepped(before, action, float(reward), info)
                        bar.set_postfix(step=film.step, frames=writer.frames)
                    ended = terminated or truncated
                    outcomes.append(episode_outcome(info, truncated) if ended else "cut")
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
