"""One typed configuration for every job (docs/training.md "Configuration").

- :mod:`.schema`: structured-config twins of the library's config dataclasses (every default written once) and the
  descriptions of their keys;
- :mod:`.jobs`: the jobs' schemas and :func:`register_configs` (Hydra's ConfigStore);
- :mod:`.validate`: :func:`check` turns a composed config into typed settings or a one-line :class:`ConfigError`.
"""

from local_flex.config.jobs import JOBS, register_configs
from local_flex.config.schema import field_docs, keys_help, structured
from local_flex.config.validate import ConfigError, Settings, check

__all__ = ["JOBS", "ConfigError", "Settings", "check", "field_docs", "keys_help", "register_configs", "structured"]
