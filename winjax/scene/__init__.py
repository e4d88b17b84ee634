"""The construction site: SceneConfig and the MJCF builder."""

from winjax.scene.builder import Scene, SceneIds, build_mjcf, build_scene
from winjax.scene.config import SceneConfig

__all__ = ["Scene", "SceneConfig", "SceneIds", "build_mjcf", "build_scene"]
