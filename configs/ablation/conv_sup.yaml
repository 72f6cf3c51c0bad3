# @package _global_
# Ablation preset: conv actor, plain TD, supervised loss
algo: {hysteresis_beta: null}
