"""The markdown table every bench module prints: the first row is the header."""
from __future__ import annotations

from typing import Sequence


def markdown(rows: Sequence[Sequence[str]]) -> str:
    """``rows`` as a GitHub markdown table (a separator after the first row)."""
    lines = ['| ' + ' | '.join(r) + ' |' for r in rows]
    lines.insert(1, '|' + '---|' * len(rows[0]))
    return '\n'.join(lines)
