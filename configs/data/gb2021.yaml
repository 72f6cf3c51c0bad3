# GB 2021 prices, carbon and temperature (../shared/data/gb-2021, or $LOCAL_FLEX_GB2021_DIR) with generated homes.
# Consecutive days from first_day_of_year (train_days: null = the whole year); held-out: eval_days (the last ones,
# or seeded days spread over every month with selection=stratified).
kind: gb2021
train_days: 24
eval_days: 7
