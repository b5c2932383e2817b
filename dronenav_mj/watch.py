"""Flights in the browser: MuJoCo's web viewer (mujoco.studio, MuJoCo >= 4) streams a policy
flying the physics world live from a headless machine, then replays the recorded flights."""

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.maps import Cell

READY = "watch: serving"
"""Start of the line printed once the viewer serves the scene (the URL follows)."""
END_HOLD_S = 1.0
"""Seconds the last frame of an episode is held before the next one starts."""


def web_viewer() -> Any:
    """mujoco.studio.launch_web, or a ValueError saying what to install."""
    try:
        from mujoco.studio import launch_web, viewer_protocol
    except ImportError:
        import mujoco

        raise ValueError(
            f"watch needs MuJoCo's web viewer (mujoco >= 4, found {mujoco.__version__}): "
            "pip install 'mujoco>=4'"
        ) from None
    return launch_web, viewer_protocol


def _scene_served() -> Any:
    """A viewer plugin whose `served` event is set once the browser can fetch the scene."""
    import mujoco
    from mujoco.studio import messages, plugin

    class SceneServed(plugin.ViewerPlugin):
        """Frames the scene and flags it once the viewer serves it (after its own handlers)."""

        def __init__(self) -> None:
            self.served = threading.Event()

        @messages.handler(priority=0)
        def on_post_model(self, event: messages.PostModelEvent) -> None:
            mujoco.mjv_defaultFreeCamera(event.model, self.viewer.camera)
            self.served.set()

    return SceneServed()


def frame_scene(model: Any, grid_size: int, cell_size: float) -> None:
    """Aim the viewer's default camera at the whole map from the south, looking down."""
    span = grid_size * cell_size
    model.stat.center[:] = (span / 2, span / 2, 0.5)
    model.stat.extent = 0.95 * span
    model.vis.global_.azimuth = 90.0
    model.vis.global_.elevation = -60.0


class _Stream:
    """Sends the env's state to the viewer every controller tick, paced to real time."""

    def __init__(self, handle: Any, env: Any, speed: float) -> None:
        self.handle, self.base, self.speed = handle, env.unwrapped, speed
        self.states: list[Any] = []
        self._t0 = time.perf_counter()
        self._sim0 = 0.0

    def restart(self) -> None:
        self._t0, self._sim0 = time.perf_counter(), float(self.base.data.time)
        self.tick(self.base)

    def tick(self, _env: Any) -> None:
        import mujoco

        model, data = self.base.model, self.base.data
        buf = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(model, data, buf, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.states.append(buf)
        self._show()
        self._pace(float(data.time) - self._sim0)

    def _show(self) -> None:
        if not self.handle.is_running():
            raise KeyboardInterrupt
        self.handle.sync(self.base.model, self.base.data)

    def hold(self, seconds: float) -> None:
        """Keep the current frame on screen for `seconds` of simulated time."""
        self._pace(float(self.base.data.time) - self._sim0 + seconds)

    def _pace(self, sim_elapsed: float) -> None:
        ahead = sim_elapsed / self.speed - (time.perf_counter() - self._t0)
        if ahead > 0:
            time.sleep(ahead)

    def replay(self) -> None:
        """Show every recorded state again at real time (a replay of the flights)."""
        import mujoco

        model, data = self.base.model, self.base.data
        dt = self.base.control_dt
        for k, state in enumerate(self.states):
            if k == 0:
                self._t0 = time.perf_counter()
            mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
            mujoco.mj_forward(model, data)
            self._show()
            self._pace(k * dt)


def watch(
    run_dir: str | Path | None = None,
    policy: str | None = None,
    world: str | None = None,
    map_spec: Any = None,
    start: Cell | None = None,
    goal: Cell | None = None,
    episodes: int = 1,
    seed: int = 0,
    port: int = 8080,
    speed: float = 1.0,
    replays: int | None = None,
) -> dict[str, Any]:
    """Fly `episodes` greedy episodes live in the browser, then replay them `replays` times
    (None: until Ctrl-C or the viewer closes); returns the outcomes."""
    from dronenav_mj.evaluate import rollout
    from dronenav_mj.video import _resolve

    if world not in (None, "physics"):
        raise ValueError("watch shows the physics world: use --world physics (or leave it out)")
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed!r}")
    launch_web, viewer_protocol = web_viewer()
    run_path = Path(run_dir) if run_dir is not None else None
    env, act, label, _ = _resolve(run_path, policy, "physics", map_spec, start, goal, seed, {})
    base = env.unwrapped
    frame_scene(base.model, base.grid.size, base.cell_size)
    config = viewer_protocol.ViewerConfig(title=f"dronenav-mj: {label}", gfx="web", http_port=port)
    served = _scene_served()
    handle = launch_web.launch(config, plugins=[served])
    stream = _Stream(handle, env, speed)
    outcomes: list[str] = []
    try:
        handle.sync(base.model, base.data)
        while not served.served.wait(0.1):
            if not handle.is_running():
                raise RuntimeError("MuJoCo's web viewer stopped before serving the scene")
            handle.sync()
        print(f"{READY} http://localhost:{port}/ ({label}; Ctrl-C to stop)", flush=True)
        base.on_tick = stream.tick
        for ep in range(episodes):
            result = rollout(
                env,
                lambda obs, info: int(act(obs, info)),
                seed=seed if ep == 0 else None,
                on_reset=lambda obs, info: stream.restart(),
            )
            outcomes.append(result["outcome"])
            print(f"episode {ep + 1}: {outcomes[-1]}", flush=True)
            stream.hold(END_HOLD_S)
        base.on_tick = None
        done = 0
        while replays is None or done < replays:
            stream.replay()
            done += 1
    except KeyboardInterrupt:
        pass
    finally:
        base.on_tick = None
        handle.close()
        env.close()
    return {"outcomes": outcomes, "label": label, "port": port}
