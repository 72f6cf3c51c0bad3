# The embedded deterministic generator (docs/scenarios.md). Evaluation days come from another seed and other
# calendar days than the training days.
kind: generator
train_days: 256
eval_days: 30
first_day_of_year: 0
path: null
system_file: system.csv
homes_file: homes.csv
