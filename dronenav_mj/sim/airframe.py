"""The airframes the physics world can fly: model file, controller gains, world scale, drag figures.

Every airframe flies the same MDP; its world is scaled to it (cell size, flight altitude) and
its gains are the cascade's of `sim.control` (per unit mass and inertia, so the position loop
keeps its bandwidth across sizes).
"""

from __future__ import annotations

from dataclasses import dataclass

from dronenav_mj.sim.control import ControlGains


@dataclass(frozen=True)
class Airframe:
    """One drone model and the world scale it flies in."""

    name: str
    """The `airframe=` name."""
    model_file: str
    """MJCF file in models/ holding the drone body, its motors and a `hover` keyframe."""
    body: str
    """Name of the drone's free body in that file."""
    gains: ControlGains
    """The controller's default gains for this airframe."""
    cell_size: float
    """Default cell size (m) of its world."""
    altitude: float
    """Default flight altitude (m)."""
    rotor_radius: float
    """Prop radius (m), for the ground effect."""
    drag: tuple[float, float] | None
    """Published linear body drag (x/y, z) in N·s/m, for `drag_xy`/`drag_z` (None: no figures)."""


AIRFRAMES: dict[str, Airframe] = {
    "quadrotor": Airframe(
        name="quadrotor",
        model_file="quadrotor.xml",
        body="quadrotor",
        gains=ControlGains(),
        cell_size=1.0,
        altitude=1.0,
        rotor_radius=0.06,
        drag=None,
    ),
    "cf2": Airframe(
        name="cf2",
        model_file="cf2.xml",
        body="cf2",
        gains=ControlGains(),
        cell_size=0.3,
        altitude=0.5,
        rotor_radius=0.023,
        drag=(5.56e-3, 6.25e-3),
    ),
}
"""Airframes by name; `quadrotor` is the default."""

DEFAULT_AIRFRAME = "quadrotor"


def get_airframe(name: object) -> Airframe:
    """The airframe of that name, or ValueError naming the known ones."""
    if not isinstance(name, str) or name not in AIRFRAMES:
        raise ValueError(f"unknown airframe {name!r} (choose from {', '.join(AIRFRAMES)})")
    return AIRFRAMES[name]


def ground_effect_gain(height: float, rotor_radius: float) -> float:
    """Cheeseman–Bennett thrust ratio in/out of ground effect, 1/(1 − (r/4h)²), h clamped ≥ r."""
    h = height if height > rotor_radius else rotor_radius
    ratio = rotor_radius / (4.0 * h)
    return 1.0 / (1.0 - ratio * ratio)
