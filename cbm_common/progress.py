"""Progress bars: tqdm on stderr, shown only when asked for and when stderr is a terminal.

tqdm's own convention (``disable=None``) turns a bar off on a stream that is not a terminal, so logs,
pipes and CI output carry no carriage-return noise; ``enabled=False`` turns it off everywhere.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tqdm.auto import tqdm

__all__ = ["progress_bar"]


def progress_bar(iterable: Any = None, *, enabled: bool = True, **options: Any) -> tqdm:
    """``tqdm(iterable, **options)`` on stderr; off unless ``enabled`` and stderr is a terminal."""
    from tqdm.auto import tqdm  # here, not at the top: a short command need not load it before it runs

    options.setdefault("file", sys.stderr)
    options.setdefault("leave", False)
    return tqdm(iterable, disable=None if enabled else True, **options)
