# python -m trainers.qlearning : the tabular Q-learning family of the paper's comparison (model.md §10).
defaults:
  - system: default
  - data: generator
  - _self_

n_homes: 10
seed: 0
device: cpu
method: omq                 # iql (own exploration, global reward) | oiq (optimum's actions) | omq (+ marginal rewards)

qlearning:
  method: ${method}
  n_levels: 10              # levels of the aggregated action mu in [0, 1]
  learning_rate: 0.1
  hysteresis_beta: null     # weight of negative TD errors (e.g. 0.5); null = plain Q-learning
  gamma: 0.0               # myopic: best with the 3-state observation (0, 0.3, 0.7, 0.9 tried)
  epsilon: 0.3              # IQL exploration, decaying linearly to epsilon_end
  epsilon_end: 0.02
  default_mu: 1.0           # OMQ's default action (mu = 1: maximum charge with all consumption)

cost_bins: 3                # local state: today's grid cost level at this step (3 bins of the day's range)
days_per_iteration: 16      # days simulated in parallel
iterations: 400
optimum_days: 64            # OIQ / OMQ: training days solved by the optimiser (at most ...)
optimum_home_days: 6400     # ... this many home-days; at least min_days
min_days: 8
eval_every: 100
results_file: results.json

hydra:
  run:
    dir: outputs/qlearning/${now:%Y-%m-%d_%H-%M-%S}_${method}_n${n_homes}_seed${seed}
  sweep:
    dir: multirun/qlearning/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${method}_n${n_homes}_seed${seed}
  job:
    chdir: false
