"""The export's progress lines: how long the export in progress has run, and loud warnings on
stderr."""
from __future__ import annotations

import sys
import time

#: when the export in progress started (perf_counter): its progress lines say how long it has run
STARTED: list[float] = []


def say(progress: bool, msg: str, *, loud: bool = False) -> None:
    if progress or loud:
        at = f" [{time.perf_counter() - STARTED[-1]:.0f} s]" if STARTED and not loud else ""
        print(msg + at, file=sys.stderr if loud else sys.stdout, flush=True)
