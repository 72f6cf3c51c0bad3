# @package _global_
# No preset: the job's own values.
