"""The Markdown of a table: pandas' ``to_markdown`` (tabulate), every cell exactly as the table formatted it."""

from __future__ import annotations

import re

import pandas as pd

from evaluation.tables import to_markdown


def test_cells_are_written_as_formatted_and_pipes_escaped():
    display = pd.DataFrame({"Method": ["HL (L2)", "SL"], "Col.% |V|": ["1.10% [0.91, 3.04]", "n/a"],
                            "runs": [2, 10], "MAE": ["1.10", "0.0500"]})
    md = to_markdown(display)
    header, rule, *rows = md.splitlines()
    assert header == "| Method | Col.% \\|V\\| | runs | MAE |"
    assert re.fullmatch(r"\|(-{3,}\|){4}", rule)
    assert rows == ["| HL (L2) | 1.10% [0.91, 3.04] | 2 | 1.10 |",  # "1.10" not re-read as the number 1.1
                    "| SL | n/a | 10 | 0.0500 |"]
    assert md.endswith(" |\n")
    assert to_markdown(display.iloc[:0]).splitlines()[0] == "| Method | Col.% \\|V\\| | runs | MAE |"
