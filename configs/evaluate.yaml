# python -m trainers.evaluate : the baselines, the optima and (optionally) a trained policy on any data.
# Every default lives in the library's config dataclasses (--help lists each key); this file holds what differs.
defaults:
  - evaluate_schema
  - system: default
  - data: generator
  - _self_
  - override hydra/job_logging: console

hydra:
  run:
    dir: .
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  output_subdir: null
  job:
    chdir: false
  help:
    template: |
      python -m trainers.evaluate [policy=<run folder | actor.pt>] [key=value ...] [group=option ...]

      The baselines, the omniscient optimum, the forecast-informed reference and a trained policy on any data.

      == Groups (group=option) ==
      $APP_CONFIG_GROUPS

      == Keys (key = default: meaning) ==
      ${local_flex_keys:evaluate}
