"""The transcription of the paper's tables matches the LaTeX source cell by cell (when shared/ is present)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stereocalib.benchmark.paper import paper_tables, published

PAPER = Path(__file__).resolve().parents[1].parent / "shared" / "paper"


def test_known_cells():
    assert published("nmae", "cvgl")["mn-cpl-a"]["fx"] == 0.005
    assert published("nmae", "cvgl")["average"]["ty"] == 94.233
    assert published("hfov_acc", "cvgl")["average"]["5"] == 0.584
    assert published("hfov_acc", "cityscapes")["mn-cpl-a"]["1"] == 0.817
    assert paper_tables()["tables"]["dataset_stats"]["values"]["cvgl"]["min"]["baseline"] == -168.0
    for table in paper_tables()["tables"].values():
        if table["metric"] in ("nmae", "hfov_acc"):
            assert len(table["values"]) == 9


@pytest.mark.skipif(not PAPER.is_dir(), reason="shared/paper not present")
def test_every_number_appears_in_the_latex():
    tex = " ".join(p.read_text() for p in PAPER.glob("*.txt"))
    numbers = set(re.findall(r"-?\d+\.\d+", tex))
    for name, table in paper_tables()["tables"].items():
        for row in table["values"].values():
            cells = row.values() if name != "dataset_stats" else [v for s in row.values() for v in s.values()]
            for v in cells:
                assert any(abs(float(n) - v) < 1e-9 for n in numbers), (name, v)
