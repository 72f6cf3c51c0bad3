# Real series in the documented CSV layout (docs/scenarios.md): <path>/<system_file> and <path>/<homes_file>.
# The last eval_days days are held out for evaluation; the others are for training.
kind: csv
path: ???
system_file: system.csv
homes_file: homes.csv
train_days: null
eval_days: 7
first_day_of_year: 0
