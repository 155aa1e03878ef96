"""Simulated object scenes (pymunk sprites, MuJoCo block stacking) and their trajectory datasets.

Importing ``data`` registers the Gymnasium ids ``daft/Sprites-v0``, ``daft/Stacking-v0`` and ``daft/PushSwitch-v0``.
"""

import gymnasium as gym

import data.envs.stacking_gl  # noqa: F401  (headless MuJoCo default; must precede any `import mujoco`)

gym.register("daft/Sprites-v0", entry_point="data.envs.sprites:SpritesEnv")
gym.register("daft/Stacking-v0", entry_point="data.envs.stacking:StackingEnv")
gym.register("daft/PushSwitch-v0", entry_point="data.envs.push_switch:PushSwitchEnv")

__all__ = ["DatasetError", "GenerationSettings", "TrajectoryDataset", "generate_dataset"]


def __getattr__(name: str):
    # Lazy, so that `import data` (which every scene worker does) stays light.
    if name in __all__:
        import data.datasets

        return getattr(data.datasets, name)
    raise AttributeError(f"module 'data' has no attribute {name!r}")
