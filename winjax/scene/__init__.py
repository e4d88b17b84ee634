"""The construction site: SceneConfig, the MJCF builder and the arm's typed link table."""

from winjax.scene.builder import LINKS, Link, Scene, SceneIds, build_mjcf, build_scene
from winjax.scene.config import SceneConfig

__all__ = ["LINKS", "Link", "Scene", "SceneConfig", "SceneIds", "build_mjcf", "build_scene"]
