"""The batched TorchRL environment of the residential energy system (docs/environment.md)."""

from local_flex.envs.flex_env import ACTION_HIGH, ACTION_LOW, ACTION_NAMES, MODES, FlexEnv
from local_flex.envs.observations import ObservationConfig

__all__ = ["ACTION_HIGH", "ACTION_LOW", "ACTION_NAMES", "MODES", "FlexEnv", "ObservationConfig"]
