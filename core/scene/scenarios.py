"""The three scene scenarios of paper Table II: table size, object count and image size together."""

from __future__ import annotations

from types import MappingProxyType

from pydantic import Field

from biggrasp.config import Config
from biggrasp.errors import ConfigError
from biggrasp.render.camera import CameraConfig
from biggrasp.scene.clutter import ClutterConfig


class Scenario(Config):
    """A named pairing of clutter settings and camera."""

    name: str
    description: str = ""
    clutter: ClutterConfig = Field(default_factory=ClutterConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)


SCENARIOS = MappingProxyType(
    {
        "s1": Scenario(
            name="s1",
            description="0.35 m table, up to 20 stacked objects, 240 x 240 px (the training scenes)",
            clutter=ClutterConfig(table_size_m=0.35, min_objects=10, max_objects=20),
            camera=CameraConfig(width_px=240, height_px=240),
        ),
        "s2": Scenario(
            name="s2",
            description="0.70 m table, 40 objects, 480 x 480 px (sparser clutter)",
            clutter=ClutterConfig(table_size_m=0.70, min_objects=40, max_objects=40),
            camera=CameraConfig(width_px=480, height_px=480),
        ),
        "s3": Scenario(
            name="s3",
            description="0.70 m table, 80 objects, 480 x 480 px (same density as s1)",
            clutter=ClutterConfig(table_size_m=0.70, min_objects=80, max_objects=80),
            camera=CameraConfig(width_px=480, height_px=480),
        ),
    }
)


def scenario(name: str) -> Scenario:
    """The scenario called `name`; a ConfigError listing the known ones otherwise."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
