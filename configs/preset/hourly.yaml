# @package _global_
# Hourly mode (one action per home and step) with what it needs to learn from the demonstrations: the supervised
# term ten times heavier than in day-ahead mode. With the default weight the critic's noisy per-step gradient
# outweighs the imitation (0.47 of the optimum at 10 homes against 0.94; docs/results/learning.md).
mode: hourly
algo: {supervised_coef: 10.0}
