"""The paper's published reference numbers, read from the one data file `paper_numbers.yaml`."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import yaml

PAPER_FILE = Path(__file__).with_name("paper_numbers.yaml")


@lru_cache(maxsize=1)
def paper_numbers() -> dict:
    return yaml.safe_load(PAPER_FILE.read_text())


def paper_row(table: str, row: str, group: str | None = None) -> dict:
    """{column: value} of one row of a paper table (percentages as printed), e.g.
    paper_row("main_results", "astar", "social_hm3d")."""
    tab = paper_numbers()[table]
    values = (tab[group] if group else tab)[row]
    return dict(zip(tab["columns"], values))
