# python -m trainers.facmac : FACMAC (and the MADDPG / IDDPG comparators) on the residential energy system.
# Every default lives in the library's config dataclasses (python -m trainers.facmac --help lists each key with its
# default and meaning); this file holds only what the job changes. Override any key on the command line, e.g.
#   python -m trainers.facmac n_homes=30 seed=3 algo.hysteresis_beta=null model.actor=linear device=cuda
defaults:
  - facmac_schema
  - system: default
  - data: generator
  - _self_
  - preset: none              # a named set of overrides (configs/preset/): quick (seconds), paper (its information)
  - ablation: none            # a cell of the paper's ablation (configs/ablation/), applied last
  - override hydra/job_logging: console

observation:                  # the public grid cost and the home's own forecast series
  forecast: [grid_cost, t_out, ev_plugged, ev_driving, demand, pv]
data:
  val_days: 16                # validation days: learning curves and the kept actor, never trained on

hydra:
  run:
    dir: .                    # the run folder is the job's own (output.root / output.dir), made after validation
  sweep:
    dir: multirun/facmac/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  output_subdir: null
  job:
    chdir: false
  help:
    template: |
      python -m trainers.facmac [key=value ...] [group=option ...] [-m for a sweep]

      FACMAC (and the MADDPG / IDDPG comparators) on the residential energy system (docs/training.md).

      == Groups (group=option) ==
      $APP_CONFIG_GROUPS

      == Keys (key = default: meaning) ==
      ${local_flex_keys:facmac}

      Use --cfg job to print the composed config, --hydra-help for Hydra's own options.
