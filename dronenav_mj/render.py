"""Drawing: the grid world's top-down picture, MuJoCo offscreen frames, text overlays.

Video files and the episodes they show are `dronenav_mj.video`'s (this module sits below the
envs, which draw with it; the video layer sits above training and evaluation).
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable, Sequence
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
MAX_GEOMS = 10000
"""Geoms a frame's scene holds (mujoco.Renderer's default), the trail's included."""

GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"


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
    """Top-down RGB image (north up): cells, pillars, movers (cell units), goal, trail, drone.

    On a 3D map it shows the drone's layer: that layer's obstacle voxels as full squares, the
    trail in it, and the start and goal where they are in it.
    """
    n, p = grid.size, cell_pixels
    obstacles, start, layer = grid.obstacles, grid.start, cell[2:]
    if layer:
        obstacles = frozenset(c[:2] for c in obstacles if c[2:] == layer)
        trail = [c[:2] for c in trail if c[2:] == layer]
        start = start[:2] if start[2:] == layer else None
        goal = goal[:2] if goal[2:] == layer else None
    img = np.empty((n * p, n * p, 3), dtype=np.uint8)
    img[:] = FREE_RGB

    def box(c: Cell, rgb: tuple[int, int, int], inset: int = 0) -> None:
        x, y = c
        r0 = (n - 1 - y) * p + inset
        c0 = x * p + inset
        img[r0 : r0 + p - 2 * inset, c0 : c0 + p - 2 * inset] = rgb

    for c in trail:
        if grid.in_bounds((*c, *layer)) and c not in obstacles:
            box(c, TRAIL_RGB, p // 4)
    if start is not None:
        box(start, START_RGB, p // 3)
    if goal is not None:
        box(goal, GOAL_RGB, 2)
    yy, xx = np.mgrid[0:p, 0:p]
    disc = (xx - (p - 1) / 2) ** 2 + (yy - (p - 1) / 2) ** 2 <= (0.3 * p) ** 2
    if layer:
        disc[:] = True  # a voxel fills its cell
    for x, y in obstacles:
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
    from dronenav_mj.mdp import HOVER, MOVES, MOVES_3D

    if len(before) == 3:  # a climb or descent shows no horizontal motion
        dx, dy = MOVES_3D[action][:2]
    else:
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


@functools.lru_cache(maxsize=8)
def _overlay_font(size: int) -> Any:
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


@functools.lru_cache(maxsize=512)
def _text_width(size: int, line: str) -> float:
    return float(_overlay_font(size).getlength(line))


@functools.lru_cache(maxsize=256)
def _text_mask(size: int, line: str) -> tuple[Any, int, int]:
    """The line's ink as an L image, with the offset of its draw origin inside that image.

    Pasting white through it is what drawing the text does (both blend the ink by the glyph
    mask), so a line shown on many frames is laid out and rasterised once."""
    from PIL import Image, ImageDraw

    left, top, right, bottom = _overlay_font(size).getbbox(line)
    ox, oy = size + max(0, -int(left)), size + max(0, -int(top))
    mask = Image.new("L", (ox + int(right) + size, oy + int(bottom) + size), 0)
    ImageDraw.Draw(mask).text((ox, oy), line, font=_overlay_font(size), fill=255)
    return mask, ox, oy


def draw_overlay(
    frame: np.ndarray, lines: Sequence[str], origin: tuple[int, int] = (0, 0)
) -> np.ndarray:
    """A copy of `frame` with `lines` of text on a translucent dark box at `origin` (x, y)."""
    from PIL import Image, ImageDraw

    out = np.array(frame, dtype=np.uint8, order="C")
    h, w = out.shape[:2]
    size = max(9, min(h, w) // 28)
    pad, gap = max(3, size // 3), max(1, size // 5)
    box_w = int(max((_text_width(size, line) for line in lines), default=0)) + 2 * pad
    box_h = len(lines) * (size + gap) - gap + 2 * pad
    x0, y0 = (int(v) for v in origin)
    # only the box and the text's ink (within a font size of it) change: compose that corner
    left, top = max(0, x0), max(0, y0)
    right, bottom = min(w, x0 + box_w + 1 + size), min(h, y0 + box_h + 1 + size)
    if left >= right or top >= bottom:
        return out
    img = Image.fromarray(out[top:bottom, left:right]).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    bx, by = x0 - left, y0 - top
    draw.rectangle([bx, by, bx + box_w, by + box_h], fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        mask, ox, oy = _text_mask(size, line)
        layer.paste((255, 255, 255, 255), (bx + pad - ox, by + pad + i * (size + gap) - oy), mask)
    out[top:bottom, left:right] = np.asarray(Image.alpha_composite(img, layer).convert("RGB"))
    return out


# ---------------------------------------------------------------- MuJoCo frames


class MujocoFrames:
    """Offscreen RGB frames of a MuJoCo model, shadows/reflections off (mujoco.Renderer's way).

    Shadows and reflections are set per frame (they halve the frame rate on Mesa's llvmpipe).
    A frame is made in two halves: `fill` takes the picture of the current `data` into a scene
    (no GL), `draw` renders a filled scene with the GL context, on the thread that made this
    object; `render` does both, and `FrameStream` runs `draw` on a thread of its own.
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
        skybox: bool = True,
    ) -> None:
        """`samples`: multisample anti-aliasing, off by default (it costs ~3× on llvmpipe);
        None uses the model's visual/quality offsamples. `skybox=False` leaves the sky black
        (on llvmpipe the skybox costs about a fifth of a frame)."""
        mujoco = import_mujoco()

        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.model, self.data = model, data
        self.width, self.height = int(width), int(height)
        self.shadows, self.reflections = bool(shadows), bool(reflections)
        self.skybox = bool(skybox)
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
        self._gl: Any = None
        self._context: Any = None
        try:
            self._gl = mujoco.GLContext(self.width, self.height)
            self._gl.make_current()
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except Exception as exc:
            self.close()
            raise RenderUnavailableError(gl_help(exc)) from exc
        finally:
            vis.offwidth, vis.offheight, quality.offsamples = saved
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._option = mujoco.MjvOption()
        self.scene = self.new_scene()
        self._mjtRndFlag = mujoco.mjtRndFlag
        self._scratch = mujoco.MjvGeom()
        self._trail_cache: list[tuple[Any, ...]] = []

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
        return self.draw(self.fill(self.scene, camera, trail))

    def new_scene(self) -> Any:
        """An empty scene to `fill` (as many geoms as mujoco.Renderer's)."""
        import mujoco

        return mujoco.MjvScene(self.model, maxgeom=MAX_GEOMS)

    def fill(
        self, scene: Any, camera: str | int | None = None, trail: Sequence[Sequence[float]] = ()
    ) -> Any:
        """`scene` with the picture of the current `data` from a camera, `trail` drawn in."""
        import mujoco

        cid = self.camera if camera is None else self._camera_id(camera)
        cam = mujoco.MjvCamera()
        cam.fixedcamid = cid
        if cid == -1:
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(self.model, cam)
        else:
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        mujoco.mjv_updateScene(
            self.model, self.data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, scene
        )
        scene.flags[self._mjtRndFlag.mjRND_SHADOW] = self.shadows
        scene.flags[self._mjtRndFlag.mjRND_REFLECTION] = self.reflections
        scene.flags[self._mjtRndFlag.mjRND_SKYBOX] = self.skybox
        if len(trail) > 1:
            self._draw_trail(scene, trail)
        return scene

    def draw(self, scene: Any) -> np.ndarray:
        """Render a filled scene: a new (height, width, 3) uint8 frame, top row first."""
        import mujoco

        if self._context is None:
            raise RuntimeError("these MujocoFrames are closed")
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._gl.make_current()  # another context of this thread may be current
        mujoco.mjr_render(self._rect, scene, self._context)
        mujoco.mjr_readPixels(frame, None, self._rect, self._context)
        return frame[::-1].copy()  # GL's first row is the bottom one

    def _draw_trail(self, scene: Any, points: Sequence[Sequence[float]]) -> None:
        import mujoco

        line, geoms, rgba = mujoco.mjtGeom.mjGEOM_LINE, scene.geoms, TRAIL_RGBA
        init, cache = mujoco.mjv_initGeom, self._trail_cache
        kept: list[tuple[Any, ...]] = []
        ngeom, room = scene.ngeom, min(scene.maxgeom, scene.ngeom + len(points) - 1)
        start = tuple(points[0])
        for i in range(1, len(points)):
            if ngeom >= room:
                break
            end = tuple(points[i])
            # a trail grows at its end: the segments drawn last frame are mostly drawn again
            seg = cache[i - 1] if i - 1 < len(cache) else None
            if seg is None or seg[0] != start or seg[1] != end:
                seg = (start, end, *self._segment(start, end))
            kept.append(seg)
            init(geoms[ngeom], line, seg[2], seg[3], seg[4], rgba)
            ngeom += 1
            start = end
        scene.ngeom = ngeom
        self._trail_cache = kept

    def _segment(
        self, p0: Sequence[float], p1: Sequence[float]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(size, pos, mat) that `mjv_connector` gives a trail line from p0 to p1."""
        import mujoco

        geom = self._scratch
        zero3, eye9 = np.zeros(3), np.eye(3).ravel()
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zero3, zero3, eye9, TRAIL_RGBA)
        mujoco.mjv_connector(
            geom,
            mujoco.mjtGeom.mjGEOM_LINE,
            TRAIL_WIDTH,
            np.asarray(p0, dtype=np.float64),
            np.asarray(p1, dtype=np.float64),
        )
        return (
            np.array(geom.size, dtype=np.float64),
            np.array(geom.pos, dtype=np.float64),
            np.array(geom.mat, dtype=np.float64).ravel(),
        )

    def close(self) -> None:
        """Free the GL context (on the thread that made it)."""
        gl, context = getattr(self, "_gl", None), getattr(self, "_context", None)
        self._gl = self._context = None
        if context is not None:
            gl.make_current()
            context.free()
        if gl is not None:
            gl.free()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


class FrameStream:
    """MujocoFrames whose GL work runs on a render thread of its own, frames handed on in order.

    `submit` fills a scene with the current `data` on the calling thread (a few hundred
    microseconds) and returns; the render thread draws it (MuJoCo releases the GIL in GL) and
    calls `deliver(frame)`, so the caller simulates the next frame meanwhile. At most `depth`
    scenes are in flight; `render` waits for its own frame, after every frame submitted before.
    An error on the render thread is raised by the next call.
    """

    def __init__(
        self,
        model: Any,
        data: Any,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
        depth: int = 3,
        **options: Any,
    ) -> None:
        import queue
        import threading

        self._jobs: queue.Queue[tuple[Any, Callable[[np.ndarray], None]] | None] = queue.Queue()
        self._free: queue.Queue[Any] = queue.Queue()
        self._error: BaseException | None = None
        self._stop = False
        made: queue.Queue[MujocoFrames | BaseException] = queue.Queue()

        def run() -> None:
            try:
                frames = MujocoFrames(model, data, width, height, camera, **options)
            except BaseException as exc:
                made.put(exc)
                return
            made.put(frames)
            try:
                self._serve(frames)
            finally:
                frames.close()

        self._thread = threading.Thread(target=run, name="frame-stream", daemon=True)
        self._thread.start()
        got = made.get()
        if isinstance(got, BaseException):
            self._thread.join()
            raise got
        self.frames = got
        for _ in range(max(1, int(depth))):
            self._free.put(got.new_scene())

    def _serve(self, frames: MujocoFrames) -> None:
        """The render thread: draw queued scenes and deliver their frames until None."""
        while True:
            job = self._jobs.get()
            if job is None:
                return
            scene, deliver = job
            try:
                if self._error is None and not self._stop:
                    deliver(frames.draw(scene))
            except BaseException as exc:  # raised by the caller's next call
                self._error = exc
            finally:
                self._free.put(scene)

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def submit(
        self, deliver: Callable[[np.ndarray], None], trail: Sequence[Sequence[float]] = ()
    ) -> None:
        """Take the current picture now; `deliver(frame)` gets it on the render thread."""
        self._raise()
        scene = self._free.get()
        self._jobs.put((self.frames.fill(scene, None, trail), deliver))

    def render(self, trail: Sequence[Sequence[float]] = ()) -> np.ndarray:
        """The current picture, rendered after every frame submitted before it."""
        import queue

        done: queue.Queue[np.ndarray] = queue.Queue()
        self.submit(done.put, trail)
        while True:
            try:
                return done.get(timeout=0.05)
            except queue.Empty:
                self._raise()
                if not self._thread.is_alive():
                    raise RuntimeError("the render thread ended") from None

    def close(self, wait: bool = True) -> None:
        """Stop the render thread once it has delivered what was submitted, and free its GL
        context; `wait=False` (after an error elsewhere) drops what is still queued and does
        not wait for the thread."""
        if not wait:
            self._stop = True
        self._jobs.put(None)
        if wait:
            self._thread.join()
            self._raise()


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
