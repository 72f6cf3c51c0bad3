# @package _global_
# Ablation preset: linear actor, hysteresis, no supervised loss
model: {actor: linear}
algo: {supervised_coef: 0.0}
replay: {demo_days: 0}
