"""Stage messages of a multi-stage run on stderr, and the time each stage took."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from typing import Any

__all__ = ["StageProgress"]


class StageProgress:
    """Stage messages on stderr (``[k/n] stage ...  done in x s``) and the per-stage timings."""

    def __init__(self, n_stages: int, enabled: bool) -> None:
        self.n, self.k, self.enabled = n_stages, 0, enabled
        self.timings: list[dict[str, Any]] = []
        self.t0 = time.perf_counter()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        self.k += 1
        if self.enabled:
            print(f"[{self.k}/{self.n}] {name} ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        yield
        dt = time.perf_counter() - t
        self.timings.append({"stage": name, "seconds": dt})
        if self.enabled:
            total = time.perf_counter() - self.t0
            print(f"[{self.k}/{self.n}] {name}: done in {dt:.1f} s (total {total:.0f} s)", file=sys.stderr, flush=True)
