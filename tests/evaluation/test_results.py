"""The results table helpers: markdown rendering keeps integer columns integer and shows NaN as a dash."""

import math

import pandas as pd

from local_flex.evaluation.results import markdown_table


def test_markdown_table_keeps_integers_among_float_columns():
    frame = pd.DataFrame({"n_homes": [10, 300], "ratio": [1.4167, math.nan]})
    table = markdown_table(frame, {"n_homes": "homes", "ratio": "time ratio"})
    assert table.splitlines() == ["| homes | time ratio |", "|---|---|", "| 10 | 1.42 |", "| 300 | - |"]
