"""Progress bars for long runs (the sec. 4.1 grid, the path, the bench, identification).

A bar (tqdm) is drawn only when its stream -- standard error unless given -- is a
terminal; in CI logs, pipes and files nothing is written. ``FJ_PROGRESS=0`` turns the bars
off on a terminal too, ``FJ_PROGRESS=1`` forces them on (e.g. to see them through ``tee``).
"""
from __future__ import annotations

import os
import sys
from typing import IO, Iterable

from tqdm import tqdm


def shown(stream: IO | None = None) -> bool:
    """Whether a bar on ``stream`` (default ``sys.stderr``) is drawn: a TTY, or $FJ_PROGRESS."""
    forced = os.environ.get('FJ_PROGRESS', '').strip()
    if forced in ('0', '1'):
        return forced == '1'
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):      # no isatty, or a closed stream
        return False


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = '',
             unit: str = 'it', stream: IO | None = None, leave: bool = False) -> tqdm:
    """A tqdm bar over ``iterable`` (or a manual one of ``total`` steps: ``.update(n)``),
    disabled unless :func:`shown`. ``leave=False``: the bar disappears when done, so a
    terminal keeps only the run's own output."""
    stream = sys.stderr if stream is None else stream
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=stream, leave=leave,
                disable=not shown(stream), dynamic_ncols=True, mininterval=0.5)
