"""The one Markdown table formatter: its three number styles, DataFrames and rows alike."""

import numpy as np
import pandas as pd
import pytest

from safeopt.errors import ModelError
from safeopt.tables import format_value, markdown_table


def test_rows_and_a_dataframe_give_the_same_table():
    rows = [{"a": "x", "b": 0.5}, {"a": "y", "b": float("nan")}]
    text = markdown_table(rows, ["a", "b"])
    assert text == "| a | b |\n|---|---|\n| x | 0.5000 |\n| y | - |"
    assert markdown_table(pd.DataFrame(rows), style="fixed") == text


@pytest.mark.parametrize(("style", "value", "shown"), [
    ("fixed", 1.5e-5, "1.500e-05"), ("fixed", 2e5, "2.000e+05"), ("fixed", 0.0, "0.0000"), ("fixed", True, "True"),
    ("general", True, "yes"), ("general", 0.123456, "0.1235"), ("general", 1e-4, "1.00e-04"), ("general", 0.0, "0"),
    ("short", np.float64(0.12345), "0.123"), ("short", 12.345, "12.35"), ("short", float("inf"), "inf"),
    ("short", float("nan"), "-"), ("short", 3, "3"),
])
def test_number_styles(style, value, shown):
    assert format_value(value, style) == shown


def test_an_unknown_style_or_missing_columns_are_refused():
    with pytest.raises(ModelError, match="unknown number style 'wide'; choose from fixed, general, short"):
        markdown_table([], ["a"], style="wide")
    with pytest.raises(ModelError, match="give the columns"):
        markdown_table([{"a": 1}])


def test_the_merge_reports_use_the_short_style():
    from safeopt.merge.report import md_table

    df = pd.DataFrame({"policy": ["bc"], "mean_correction": [0.01234]})
    assert md_table(df) == markdown_table(df, style="short") == \
        "| policy | mean_correction |\n|---|---|\n| bc | 0.0123 |"
