"""Refresh the README's result tables from the committed benchmark cells.

Each block between ``<!-- results:NAME -->`` and ``<!-- /results -->`` in the README is replaced: NAME a protocol
(its headline table, ``stereocalib.benchmark.tables.headline_table``) or ``FRAMES-vs-EPISODES`` (the split-gap
table of two protocols). Nothing else in the file changes; it is written atomically.

Usage: python bench/readme_tables.py [--readme README.md] [--results bench/results]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.benchmark.tables import headline_table, load_results, split_gap_table

BLOCK = re.compile(r"(<!-- results:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)


def block(name: str, results: dict[str, dict]) -> str | None:
    """The new text of block NAME, or None when the results it needs are not there (the block is kept)."""
    if "-vs-" in name:
        frames, episodes = name.split("-vs-")
        if frames in results and episodes in results:
            return split_gap_table(results[frames], results[episodes])
        return None
    return headline_table(results[name]) if name in results else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--results", type=Path, default=Path("bench/results"))
    args = parser.parse_args()
    results = load_results(args.results)
    text = args.readme.read_text(encoding="utf-8")
    done, kept = [], []

    def replace(m: re.Match) -> str:
        new = block(m["name"], results)
        (kept if new is None else done).append(m["name"])
        return m[0] if new is None else m[1] + new + m[4]

    text = BLOCK.sub(replace, text)
    atomic_write_text(args.readme, text)
    missing = f"; no results for {', '.join(kept)}" if kept else ""
    print(f"{args.readme}: refreshed {', '.join(done) or 'no blocks'}{missing}")


if __name__ == "__main__":
    main()
