"""The results table helpers: markdown rendering keeps integer columns integer and shows NaN as a dash."""

import math

import pandas as pd
import pytest

from local_flex.evaluation.results import markdown_table


def test_markdown_table_keeps_integers_among_float_columns():
    frame = pd.DataFrame({"n_homes": [10, 300], "ratio": [1.4167, math.nan]})
    table = markdown_table(frame, {"n_homes": "homes", "ratio": "time ratio"})
    assert table.splitlines() == ["| homes | time ratio |", "|---|---|", "| 10 | 1.42 |", "| 300 | - |"]


def test_learning_curves_figure_draws_every_run_against_updates_and_time(tmp_path):
    from matplotlib.image import imread

    from local_flex.evaluation import figures as figs

    curve = [{"updates": 16 * i, "train_s": 2.0 * i, "fraction_of_optimum": 0.1 * i} for i in range(1, 6)]
    path = figs.learning_curves({"facmac": curve, "maddpg": curve[:3]}, tmp_path / "curves.png", title="30 homes")
    image = imread(path)
    assert image.shape[0] > 100 and image.shape[1] > 2 * image.shape[0] // 2  # two panels side by side
    assert image[..., :3].std() > 0.05  # something is drawn
    assert not list(tmp_path.glob(".*tmp*"))
    for bad in ({"facmac": []}, {"facmac": [{"updates": 1, "fraction_of_optimum": 0.2}]}):
        with pytest.raises(ValueError, match="learning curve 'facmac'"):
            figs.learning_curves(bad, tmp_path / "bad.png")
