# Real series in the documented CSV layout (docs/scenarios.md): <path>/<system_file>, <path>/<homes_file> and
# optionally <path>/<attributes_file>. The fleet is the file's homes. Held-out days: eval_days of them (the last
# ones, or seeded days spread over every month with selection=stratified); eval_days=all evaluates every day.
kind: csv
path: ???
eval_days: 7
