"""The paper's published numbers (Tables 1-6 and the dataset statistics), to set beside ours.

Transcribed from the paper's LaTeX source into ``assets/paper_tables.json``; the file records its
source. They are references to compare with: the authors' NMAE uses the signed mean and their HFoV
"degrees" are radians (docs/design.md section 2), so compare with our ``nmae_paper`` column, not ``nmae``.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

#: Which published table holds which (metric, data) cell.
TABLES = {
    ("nmae", "cvgl"): "table1",
    ("nmae", "tsinghua-daimler"): "table2",
    ("nmae", "cityscapes"): "table3",
    ("hfov_acc", "cvgl"): "table4",
    ("hfov_acc", "tsinghua-daimler"): "table5",
    ("hfov_acc", "cityscapes"): "table6",
}


@cache
def paper_tables() -> dict:
    """The whole transcription: ``{"source": str, "tables": {name: {label, metric, data, caption, values}}}``."""
    text = resources.files("stereocalib.assets").joinpath("paper_tables.json").read_text(encoding="utf-8")
    return json.loads(text)


def published(metric: str, data: str) -> dict[str, dict[str, float]]:
    """``{method: {column: value}}`` of the paper's table for ``metric`` ('nmae' or 'hfov_acc') on ``data``."""
    return paper_tables()["tables"][TABLES[(metric, data)]]["values"]
