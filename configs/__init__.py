"""The jobs' Hydra configs, shipped as a package so that an installed ``local_flex`` runs from any folder.

``<job>.yaml`` names its schema (``<job>_schema``, registered by :func:`local_flex.config.register_configs`) first
and holds only what the job changes; every default lives in the library's config dataclasses.
"""
