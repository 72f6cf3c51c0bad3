"""The batched TorchRL environment of the residential energy system (docs/environment.md)."""

from local_flex.envs.flex_env import MODES, FlexEnv
from local_flex.envs.observations import ObservationConfig

__all__ = ["MODES", "FlexEnv", "ObservationConfig"]
