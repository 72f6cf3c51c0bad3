# Real series in the documented CSV layout (docs/scenarios.md): <path>/<system_file>, <path>/<homes_file> and
# optionally <path>/<attributes_file>. The fleet is the file's homes. Held-out days: eval_days of them (the last
# ones, or seeded days spread over every month with selection=stratified); eval_days=all evaluates every day.
kind: csv
path: ???
system_file: system.csv
homes_file: homes.csv
attributes_file: null      # optional home attributes (pv_peak_kwp, has_heating, ev_capacity_kwh, ...)
train_days: null           # null: every day not held out
eval_days: 7
val_days: 0
selection: last            # last | stratified
timestamps: start          # end: hour-ending timestamps (01:00 .. 24:00)
currency: null             # null: what the price column names (price_eur_per_kwh -> EUR), else GBP
ev: auto                   # auto (the file's EV columns, else generated EVs) | data | generator | none
first_day_of_year: 0
