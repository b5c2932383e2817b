"""Every config is a frozen dataclass that checks its values when it is made, naming the bad one."""

from __future__ import annotations

import dataclasses

import mujoco
import pytest

import dronenav_mj  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dronenav_mj.agents.anidvn import ANIDVNConfig
from dronenav_mj.agents.dqn import DQNConfig
from dronenav_mj.agents.qlearning import QLearningConfig
from dronenav_mj.experiments.reproduce import PROFILES
from dronenav_mj.maps import load_map
from dronenav_mj.mdp import RewardConfig
from dronenav_mj.sim.control import ControlGains
from dronenav_mj.sim.scene import MODELS_DIR, WORLD_XML, SceneConfig, build_scene

CONFIGS = [ANIDVNConfig, DQNConfig, QLearningConfig, RewardConfig, ControlGains]
BAD = {
    ANIDVNConfig: ("gamma", 1.5),
    DQNConfig: ("batch_size", 0),
    QLearningConfig: ("alpha", -1.0),
    RewardConfig: ("goal", float("nan")),
    ControlGains: ("kp_xy", -1.0),
}


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_config_is_frozen_and_checked_at_construction(cls: type) -> None:
    config = cls()
    name = dataclasses.fields(config)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(config, name, getattr(config, name))
    field, value = BAD[cls]
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


def test_profiles_are_frozen_and_named_by_keyword() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PROFILES["quick"].seeds = 1  # type: ignore[misc]
    with pytest.raises(TypeError):
        type(PROFILES["quick"])("x", 1, 1, 1, 1, (), 0, 1, 0.0, 0.0)  # type: ignore[misc]


def test_every_scene_takes_its_look_from_world_xml() -> None:
    """The generated scenes and the sample scene.xml show what models/world.xml says."""
    look = mujoco.MjModel.from_xml_path(str(WORLD_XML))
    built = build_scene(load_map("physics5"), SceneConfig(cell_size=0.5)).model
    sample = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "scene.xml"))
    for model in (built, sample):
        assert model.vis.global_.azimuth == look.vis.global_.azimuth == -120.0
        assert model.vis.global_.elevation == look.vis.global_.elevation
        assert (model.vis.headlight.diffuse == look.vis.headlight.diffuse).all()
        for name in ("floor", "pillar", "goal"):
            assert (model.material(name).rgba == look.material(name).rgba).all()
    assert list(built.material("floor").texrepeat) == [2.0, 2.0]  # one square per 0.5 m cell


def test_run_config_is_frozen_and_changed_by_replace() -> None:
    from dronenav_mj.config import RunConfig

    cfg = RunConfig(world="physics", env={"wind": 0.5})
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.episodes = 1  # type: ignore[misc]
    other = dataclasses.replace(cfg, episodes=3)
    assert other.episodes == 3 and cfg.episodes == 2000
    assert RunConfig.from_dict(other.to_dict()) == other
