# python -m trainers.qlearning : the tabular Q-learning family of the paper's comparison (model.md §10).
# Every default lives in the library's config dataclasses (--help lists each key); this file holds what differs.
defaults:
  - qlearning_schema
  - system: default
  - data: generator
  - _self_
  - override hydra/job_logging: console

data:
  val_days: 16                # validation days: the learning curve and hyperparameter choices, never trained on

hydra:
  run:
    dir: .
  sweep:
    dir: multirun/qlearning/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  output_subdir: null
  job:
    chdir: false
  help:
    template: |
      python -m trainers.qlearning [key=value ...] [group=option ...] [-m for a sweep]

      The tabular Q-learning family (IQL, OIQ, OMQ) with the aggregated action (docs/training.md).

      == Groups (group=option) ==
      $APP_CONFIG_GROUPS

      == Keys (key = default: meaning) ==
      ${local_flex_keys:qlearning}
