"""The lean offscreen camera of the MuJoCo scenes: an RGB image and per-object masks of the current state."""

from __future__ import annotations

from typing import Any

from data.envs import stacking_gl  # (must precede mujoco: picks the headless GL backend)

# isort: split
import mujoco
import numpy as np

from data.envs.base import ObjectSceneEnv

GEOM_TYPE = int(mujoco.mjtObj.mjOBJ_GEOM)  # object type of geoms in segmentation images (a plain int: fast compare)


def lean_visuals(spec: mujoco.MjSpec, height: int, width: int, lean: bool = True) -> None:
    """Render settings of a scene's ``spec``: with ``lean``, an offscreen buffer of the image size, no
    multisampling and no shadow map (the cheap setting); otherwise MuJoCo's defaults (the speed baseline)."""
    if lean:
        spec.visual.global_.offwidth = width
        spec.visual.global_.offheight = height
        spec.visual.quality.offsamples = 0
        spec.visual.quality.shadowsize = 0
    else:
        spec.visual.global_.offwidth = max(width, 640)
        spec.visual.global_.offheight = max(height, 480)
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.visual.headlight.diffuse = (0.5, 0.5, 0.5)


class SceneCamera:
    """Renders one camera of a compiled model; ``geom_object`` (ngeom,) maps each geom to its object, -1 for none.

    The renderer is created on first use (so a scene that is never rendered needs no GL context) and freed by
    ``close``.
    """

    def __init__(self, model: mujoco.MjModel, camera: int, geom_object: np.ndarray, height: int, width: int) -> None:
        self.model, self.camera, self.geom_object = model, camera, geom_object
        self.height, self.width = height, width
        self._renderer: mujoco.Renderer | None = None

    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            if stacking_gl.TOO_LATE:
                raise RuntimeError("mujoco was imported before the daft-rl scenes with neither MUJOCO_GL nor "
                                   "DISPLAY set, so it cannot render headless: set MUJOCO_GL=egl or import data first")
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._renderer

    def views(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Camera image (H, W, 3) uint8 and object masks (H, W) uint8 (0 background, i + 1 object i)."""
        renderer = self.renderer
        renderer.update_scene(data, camera=self.camera)
        image = renderer.render()
        renderer.enable_segmentation_rendering()
        seg = renderer.render()  # (H, W, 2): object id, object type
        renderer.disable_segmentation_rendering()
        is_geom = seg[..., 1] == GEOM_TYPE
        masks = np.where(is_geom, self.geom_object[np.where(is_geom, seg[..., 0], 0)] + 1, 0).astype(np.uint8)
        return image, masks

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class MujocoSceneEnv(ObjectSceneEnv):
    """What the MuJoCo scenes share: ``render`` returns the last camera image (``self._image``) in ``rgb_array``
    mode, ``close`` frees the ``self.camera``, and ``options`` returns ``self._options``."""

    camera: SceneCamera
    render_mode: str | None
    _image: np.ndarray
    _options: dict[str, Any]

    def render(self) -> np.ndarray | None:
        """The current camera image (H, W, 3) uint8 in ``rgb_array`` mode."""
        return self._image.copy() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self.camera.close()

    def options(self) -> dict[str, Any]:
        return dict(self._options)
