# python -m trainers.evaluate : the baselines (and the optimum) on held-out days.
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
dtype: float32
policy: null          # a run folder or actor.pt to evaluate (its observation and information settings are used)
name: null            # the policy's label in the table (default: "policy")
override_information: false  # true: use this config's forecast instead of the one the actor was trained with
optimum: true         # also solve the omniscient optimum (and, with a forecast, the forecast-informed reference)
example_day: 0        # which evaluation day the example_day.png shows
results_file: results.json

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  job:
    chdir: false
