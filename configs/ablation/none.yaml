# @package _global_
# No ablation: the defaults of configs/facmac.yaml (conv actor, hysteresis, supervised loss).
