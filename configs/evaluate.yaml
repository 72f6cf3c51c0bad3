# python -m trainers.evaluate : the baselines (and the optimum) on held-out days.
defaults:
  - system: default
  - data: generator
  - _self_

n_homes: 10
seed: 0
device: cpu
dtype: float32
optimum: true         # also solve the omniscient optimum (cvxpy + Clarabel) and report the fraction of it
results_file: results.json

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}_n${n_homes}_seed${seed}
  job:
    chdir: false
