# @package _global_
# Ablation preset: conv actor, hysteresis, supervised loss (the defaults)

