# python -m trainers.qlearning : the tabular Q-learning family of the paper's comparison (model.md §10).
defaults:
  - system: default
  - data: generator
  - _self_

n_homes: null                 # fleet size; null: the data's (CSV homes), or 10 for generated homes
seed: 0
forecast:                     # what homes are told before the day (docs/scenarios.md, "Forecasts")
  kind: realistic             # perfect (foresight: an upper bound) | persistence | noisy | realistic
  lag_days: 1                 # persistence: 1 = the previous day, 7 = the same weekday last week
  carbon_mape: 0.10           # noisy: carbon intensity error (mean absolute percentage)
  t_out_sigma_k: 1.5          # noisy: outdoor temperature error (std, K)
  home_mape: 0.25             # noisy: own demand, PV and trip energy error
  ev_plan: times_known        # known | times_known (plug-in times known, trip energy forecast)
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
    dir: outputs/qlearning/${now:%Y-%m-%d_%H-%M-%S}_${method}_seed${seed}
  sweep:
    dir: multirun/qlearning/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${method}_seed${seed}
  job:
    chdir: false
