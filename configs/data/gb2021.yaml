# GB 2021 prices, carbon and temperature (../shared/data/gb-2021, or $LOCAL_FLEX_GB2021_DIR) with generated homes.
# Consecutive days from first_day_of_year; the last eval_days are held out for evaluation.
kind: gb2021
path: null
train_days: 24
eval_days: 7
first_day_of_year: 0
system_file: null
homes_file: null
