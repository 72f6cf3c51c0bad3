# @package _global_
# Ablation preset: linear actor, plain TD, supervised loss
model: {actor: linear}
algo: {hysteresis_beta: null}
