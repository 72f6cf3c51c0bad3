# The embedded deterministic generator (docs/scenarios.md). Evaluation (and validation) days come from other seeds
# and other calendar days than the training days.
kind: generator
train_days: 256
eval_days: 30
val_days: 0
first_day_of_year: 0
