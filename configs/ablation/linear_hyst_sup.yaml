# @package _global_
# Ablation preset: linear actor, hysteresis, supervised loss
model: {actor: linear}
