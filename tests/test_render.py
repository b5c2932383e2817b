"""Frames: the grid world's picture, MuJoCo offscreen frames, the GL error, RecordVideo."""

import os
import subprocess
import sys
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

import dronenav_mj  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dronenav_mj import mdp
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import parse_text
from dronenav_mj.render import (
    DRONE_RGB,
    GL_PACKAGES,
    MujocoFrames,
    action_positions,
    draw_overlay,
    fit_frame,
    grid_cell_pixels,
    grid_frame,
    world_to_pixel,
)

ROOT = Path(__file__).resolve().parents[1]


def gl_env(gl: str) -> dict[str, str]:
    # mujoco's EGL import in this process set PYOPENGL_PLATFORM, which a child would inherit
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    return {**env, "MUJOCO_GL": gl}


# y=2 ..G
# y=1 .#.
# y=0 S..
TINY = parse_text("..G\n.#.\nS..\n", name="tiny")


def drone_pixels(img: np.ndarray) -> np.ndarray:
    return np.all(img == np.array(DRONE_RGB, dtype=np.uint8), axis=2)


def test_grid_frame_draws_the_drone_at_its_cell_and_between_cells():
    img = grid_frame(TINY, (0, 0), TINY.goal, cell_pixels=20)
    assert img.shape == (60, 60, 3) and img.dtype == np.uint8
    rows, cols = np.nonzero(drone_pixels(img))
    # cell (0, 0) is the south-west corner: the bottom-left block of the picture
    assert rows.min() >= 40 and cols.max() < 20
    half = grid_frame(TINY, (0, 0), TINY.goal, cell_pixels=20, drone_xy=(0.5, 0.0))
    _, cols_half = np.nonzero(drone_pixels(half))
    assert cols_half.mean() == pytest.approx(cols.mean() + 10, abs=1)


def test_action_positions_glide_bump_and_stop_at_the_pillar():
    move = action_positions((0, 0), mdp.RIGHT, "move", 4)
    assert len(move) == 4 and move[-1] == (1.0, 0.0) and move[0] == (0.25, 0.0)
    bump = action_positions((0, 0), mdp.LEFT, "off_grid", 4)
    assert bump[-1] == (0.0, 0.0) and min(x for x, _ in bump) < -0.2
    hit = action_positions((0, 1), mdp.RIGHT, "collision", 5)
    assert 0.3 < hit[-1][0] < 0.5 and hit[-1][1] == 1.0


def test_fit_frame_and_cell_pixels_honour_the_size():
    p = grid_cell_pixels(TINY, 200, 120)
    assert p == 40
    img = fit_frame(grid_frame(TINY, (0, 0), TINY.goal, cell_pixels=p), 200, 120, "left")
    assert img.shape == (120, 200, 3)
    assert drone_pixels(img[:, :120]).any() and not drone_pixels(img[:, 120:]).any()
    with pytest.raises(ValueError, match="too small"):
        grid_cell_pixels(TINY, 5, 5)


def test_overlay_writes_text_without_changing_the_size():
    frame = np.full((120, 160, 3), 200, dtype=np.uint8)
    out = draw_overlay(frame, ["step 3  up", "reward -0.10"])
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert (out[:30, :60] != 200).any() and (out[90:, 100:] == 200).all()


def whole_frame_overlay(frame, lines, origin):
    """draw_overlay's picture made the plain way: the whole frame composed with a full layer."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    size = max(9, min(h, w) // 28)
    font = ImageFont.load_default(size=size)
    img = Image.fromarray(frame).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    pad, gap = max(3, size // 3), max(1, size // 5)
    box_w = int(max((draw.textlength(t, font=font) for t in lines), default=0)) + 2 * pad
    box_h = len(lines) * (size + gap) - gap + 2 * pad
    x0, y0 = origin
    draw.rectangle([x0, y0, x0 + box_w, y0 + box_h], fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        xy = (x0 + pad, y0 + pad + i * (size + gap))
        draw.text(xy, line, font=font, fill=(255, 255, 255, 255))
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))


@pytest.mark.parametrize(
    "size,origin", [((640, 480), (0, 0)), ((200, 90), (120, 0)), ((64, 48), (-5, 3))]
)
def test_overlay_is_the_whole_frame_composite_pixel_for_pixel(size, origin):
    rng = np.random.default_rng(sum(size))
    frame = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    for t in (0.0, 0.03, 12.5, 0.03):  # new lines and lines seen before (cached)
        lines = ["astar", f"ep 1/2  t {t:.2f}s", "step 4  down", "reward -0.04", "gjpqy |[]"]
        assert np.array_equal(
            draw_overlay(frame, lines, origin), whole_frame_overlay(frame, lines, origin)
        )


# ---------------------------------------------------------------- MuJoCo frames


@pytest.fixture(scope="module")
def quad():
    from dronenav_mj.envs.physics import QuadNavEnv

    env = QuadNavEnv(TINY)
    env.reset(seed=0)
    yield env
    env.close()


def drone_patch(env, frames, img, radius=6):
    pos = env.data.xpos[env.scene.drone_body]
    u, v, depth = world_to_pixel(
        env.model, env.data, frames.camera, pos, frames.width, frames.height
    )
    assert depth > 0 and 0 <= u < frames.width and 0 <= v < frames.height
    r0, c0 = int(round(v)), int(round(u))
    return (r0, c0), img[max(0, r0 - radius) : r0 + radius, max(0, c0 - radius) : c0 + radius]


@pytest.mark.parametrize("camera,size", [("overview", (160, 120)), ("chase", (96, 64))])
def test_frames_are_not_blank_and_honour_camera_and_size(quad, camera, size):
    frames = MujocoFrames(quad.model, quad.data, size[0], size[1], camera)
    img = frames.render()
    frames.close()
    assert img.shape == (size[1], size[0], 3) and img.dtype == np.uint8
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def test_the_two_cameras_see_different_pictures(quad):
    frames = MujocoFrames(quad.model, quad.data, 96, 64, "overview")
    a, b = frames.render(), frames.render("chase")
    frames.close()
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 10


def test_frames_change_where_the_drone_moves(quad):
    frames = MujocoFrames(quad.model, quad.data, 320, 240, "overview")
    quad.reset(seed=0)
    before = frames.render()
    (r0, c0), patch_before = drone_patch(quad, frames, before)
    quad.step(mdp.RIGHT)
    quad.step(mdp.RIGHT)
    assert quad.cell == (2, 0)
    after = frames.render()
    (r1, c1), patch_after = drone_patch(quad, frames, after)
    frames.close()
    assert c1 > c0 + 20  # two cells east is well to the right in the overview
    # where the drone was, it is gone; where it is now, it appears; the rest stays put
    old_region_then = patch_before.astype(float)
    old_region_now = after[r0 - 6 : r0 + 6, c0 - 6 : c0 + 6].astype(float)
    new_region_then = before[r1 - 6 : r1 + 6, c1 - 6 : c1 + 6].astype(float)
    assert np.abs(old_region_then - old_region_now).mean() > 8
    assert np.abs(new_region_then - patch_after.astype(float)).mean() > 8
    changed = np.abs(before.astype(int) - after.astype(int)).max(axis=2) > 30
    assert 0 < changed.mean() < 0.05


def test_chase_camera_keeps_the_drone_in_view(quad):
    frames = MujocoFrames(quad.model, quad.data, 160, 120, "chase")
    quad.reset(seed=0)
    first = frames.render()
    (_, c0), _ = drone_patch(quad, frames, first)
    quad.step(mdp.RIGHT)
    quad.step(mdp.UP)
    later = frames.render()
    (_, c1), _ = drone_patch(quad, frames, later)
    frames.close()
    assert abs(c1 - c0) < 10  # the drone stays put in the picture...
    assert np.abs(first.astype(int) - later.astype(int)).mean() > 3  # ...the world moves


def test_shadows_are_off_by_default_and_can_be_turned_on(quad):
    quad.reset(seed=0)
    plain = MujocoFrames(quad.model, quad.data, 96, 64, "overview")
    shaded = MujocoFrames(quad.model, quad.data, 96, 64, "overview", shadows=True)
    assert not plain.shadows and not plain.reflections
    a, b = plain.render(), shaded.render()
    plain.close()
    shaded.close()
    assert not np.array_equal(a, b)


def test_without_the_skybox_the_sky_is_black_and_the_world_the_same(quad):
    """Physics videos record without the skybox (video.RECORD_SKYBOX): only the sky changes."""
    quad.reset(seed=0)
    sky = MujocoFrames(quad.model, quad.data, 160, 120, "overview")
    plain = MujocoFrames(quad.model, quad.data, 160, 120, "overview", skybox=False)
    a, b = sky.render(), plain.render()
    sky.close()
    plain.close()
    black = (b == 0).all(axis=2)
    assert black[0].all() and not (a[0] == 0).all(axis=1).all()  # the top row is sky
    assert 0.05 < black.mean() < 0.9 and np.array_equal(a[~black], b[~black])


def test_unknown_camera_names_the_cameras(quad):
    with pytest.raises(ValueError, match="overview"):
        MujocoFrames(quad.model, quad.data, 64, 48, "nope")


def test_frames_larger_than_the_scene_buffer_work_and_leave_the_model_alone(quad):
    width0 = int(quad.model.vis.global_.offwidth)
    frames = MujocoFrames(quad.model, quad.data, width0 + 16, 32, "overview")
    assert frames.render().shape == (32, width0 + 16, 3)
    frames.close()
    assert int(quad.model.vis.global_.offwidth) == width0


@pytest.mark.parametrize("gl", ["bogus", "osmesa"])
def test_a_missing_gl_backend_is_one_clear_line(gl):
    if gl == "osmesa" and Path("/usr/lib/x86_64-linux-gnu/libOSMesa.so.8").exists():
        pytest.skip("OSMesa is installed here, so MUJOCO_GL=osmesa works")
    # Some PyOpenGL releases import an absent OSMesa lazily, so the context is made too.
    code = (
        "import dronenav_mj.render as r\n"
        "try:\n"
        "    mujoco = r.import_mujoco()\n"
        "    xml = '<mujoco><worldbody><camera name=\"overview\"/></worldbody></mujoco>'\n"
        "    model = mujoco.MjModel.from_xml_string(xml)\n"
        "    r.MujocoFrames(model, mujoco.MjData(model), 16, 16)\n"
        "except r.RenderUnavailableError as e:\n"
        "    assert isinstance(e, ValueError) and isinstance(e, RuntimeError)\n"
        "    print(e)\n"
    )
    env = gl_env(gl)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    assert GL_PACKAGES in lines[0] and "MUJOCO_GL=egl" in lines[0] and f"MUJOCO_GL={gl}" in lines[0]


def test_cli_reports_a_missing_gl_backend_with_exit_code_2(tmp_path):
    env = gl_env("bogus")
    out = subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "video", "--policy", "astar", "--world", "physics"]
        + ["--out", str(tmp_path / "v.mp4"), "--size", "64x48", "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 2
    assert "libegl1" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- gymnasium's RecordVideo


def record_episode(env, folder: Path) -> int:
    from gymnasium.wrappers import RecordVideo

    from dronenav_mj.evaluate import astar_policy

    rec = RecordVideo(env, str(folder), episode_trigger=lambda e: True, disable_logger=True)
    policy = astar_policy(rec)
    obs, info = rec.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, term, trunc, info = rec.step(policy(obs, info))
        steps += 1
        done = term or trunc
    rec.close()
    return steps


@pytest.mark.parametrize("world", ["grid", "physics"])
def test_record_video_writes_a_file(tmp_path, world):
    pytest.importorskip("moviepy", reason="gymnasium's RecordVideo needs moviepy")
    if world == "grid":
        env = GridNavEnv(TINY, render_mode="rgb_array")
    else:
        from dronenav_mj.envs.physics import QuadNavEnv

        env = QuadNavEnv(TINY, render_mode="rgb_array", render_width=96, render_height=64)
    steps = record_episode(env, tmp_path / "videos")
    files = list((tmp_path / "videos").glob("*.mp4"))
    assert len(files) == 1
    reader = iio.get_reader(files[0])
    assert reader.count_frames() == steps + 1  # the reset frame and one per step
    frame = reader.get_data(0)
    reader.close()
    assert frame.std() > 5


def test_quadnav_env_renders_through_mujoco_frames_with_its_camera_and_size():
    from dronenav_mj.envs.physics import QuadNavEnv

    views = {}
    for camera in ("overview", "chase"):
        env = QuadNavEnv(
            TINY, render_mode="rgb_array", render_width=80, render_height=48, render_camera=camera
        )
        env.reset(seed=0)
        views[camera] = env.render()
        assert isinstance(env._renderer, MujocoFrames) and not env._renderer.shadows
        env.close()
        assert views[camera].shape == (48, 80, 3) and views[camera].std() > 10
    assert np.abs(views["overview"].astype(int) - views["chase"].astype(int)).mean() > 10


def test_frames_draw_the_flown_trail(quad):
    quad.reset(seed=0)
    frames = MujocoFrames(quad.model, quad.data, 160, 120, "overview")
    plain = frames.render()
    trail = [(0.5, 0.5, 1.0), (1.5, 0.5, 1.0), (2.5, 0.5, 1.0)]
    traced = frames.render(trail=trail)
    frames.close()

    def yellow(img):
        return int(((img[..., 0] > 180) & (img[..., 1] > 150) & (img[..., 2] < 120)).sum())

    assert yellow(plain) == 0 and yellow(traced) > 40


def test_a_trail_drawn_again_and_grown_is_drawn_as_by_a_fresh_renderer(quad):
    quad.reset(seed=0)
    trail = [(0.5 + 0.1 * i, 0.5 + 0.05 * i * i, 1.0) for i in range(12)]
    frames = MujocoFrames(quad.model, quad.data, 160, 120, "overview")
    shown = [frames.render(trail=t) for t in (trail[:6], trail[:9], trail[:9], trail[3:], trail)]
    frames.close()
    for t, img in zip((trail[:6], trail[:9], trail[:9], trail[3:], trail), shown):
        fresh = MujocoFrames(quad.model, quad.data, 160, 120, "overview")
        assert np.array_equal(fresh.render(trail=t), img)
        fresh.close()


def test_frame_stream_delivers_the_pictures_of_submit_time_in_order(quad):
    from dronenav_mj.render import FrameStream

    quad.reset(seed=0)
    plain = MujocoFrames(quad.model, quad.data, 96, 64, "chase")
    stream = FrameStream(quad.model, quad.data, 96, 64, "chase", depth=2)
    got, want = [], []
    for action in (mdp.RIGHT, mdp.UP, mdp.UP):
        quad.step(action)  # the drone moves between pictures
        want.append(plain.render())
        stream.submit(got.append)
    want.append(plain.render(trail=[(0.5, 0.5, 1.0), (1.5, 0.5, 1.0)]))
    last = stream.render(trail=[(0.5, 0.5, 1.0), (1.5, 0.5, 1.0)])
    assert len(got) == 3  # render waited for the frames before it
    for a, b in zip([*got, last], want, strict=True):
        assert np.array_equal(a, b)

    def broken(frame):
        raise OSError("disk full")

    stream.submit(broken)
    with pytest.raises(OSError, match="disk full"):
        stream.render()
    stream.close()
    plain.close()
