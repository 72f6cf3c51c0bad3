# The embedded deterministic generator (docs/scenarios.md): data.train_days (null: 256), data.eval_days (30)
# held-out days; evaluation and validation days come from other seeds and calendar days than the training days.
kind: generator
