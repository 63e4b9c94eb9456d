"""Warnings caught during an export or a quantisation, as the short lines a record keeps; and the
library notices known to be harmless here, which a long command hides and explains once
(:class:`LibraryNoise`)."""
from __future__ import annotations

import logging
import os
import re
import warnings
from contextlib import contextmanager
from dataclasses import dataclass

#: set to 1 to let the known library notices through (``drift-edge run`` hides them otherwise)
SHOW_ENV = "DRIFT_EDGE_SHOW_LIBRARY_NOISE"


#: the warnings an artifact record lists as ``deprecations``
DEPRECATIONS = (DeprecationWarning, PendingDeprecationWarning, FutureWarning)


@contextmanager
def caught_warnings(*, reemit: bool = False):
    """The one way drift-edge catches a library's warnings: every warning the block raises (each
    one shown, ``"always"``: the same warning in a second export of the same process is recorded
    too), in the list this yields. ``reemit``: emit each again once the block is done, so a
    caller's filters (pytest, ``-W error``) still see it: nothing is swallowed. A record keeps
    :func:`warning_lines` (first line of each) or :func:`message_lines` (the whole message)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    if reemit:
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def message_lines(caught, kinds: tuple = (Warning,)) -> list[str]:
    """``Category: message`` of each distinct warning of ``kinds`` in ``caught``, in order."""
    out: list[str] = []
    for w in caught:
        line = f"{w.category.__name__}: {w.message}"
        if issubclass(w.category, kinds) and line not in out:
            out.append(line)
    return out


def warning_lines(caught, limit: int = 10) -> list[str]:
    """``Category: first line of the message`` (at most 200 characters) for each distinct warning
    in ``caught`` (from ``warnings.catch_warnings(record=True)``), in order, at most ``limit``."""
    seen: list[str] = []
    for w in caught:
        msg = str(w.message).strip()
        line = f"{w.category.__name__}: {msg.splitlines()[0][:200] if msg else ''}"
        if line not in seen:
            seen.append(line)
    return seen[:limit]


@dataclass(frozen=True)
class Noise:
    """One library notice known to be harmless for what drift-edge does: a warning of ``category``,
    a log record of ``logger`` (at WARNING or below), or (neither given) a whole line a library
    prints on stderr, whose message matches ``pattern``."""
    what: str                       # how the one explaining line names it
    pattern: str                    # regular expression searched in the message (a line: matched whole)
    category: type | None = None    # a warning category (subclasses match)
    logger: str | None = None       # the logger that emits it

    @property
    def is_line(self) -> bool:
        return self.category is None and self.logger is None

    def matches_warning(self, message: str, category: type) -> bool:
        return (self.category is not None and issubclass(category, self.category)
                and re.search(self.pattern, message) is not None)

    def matches_record(self, record: logging.LogRecord) -> bool:
        return (self.logger is not None and record.levelno <= logging.WARNING
                and (record.name == self.logger or record.name.startswith(self.logger + "."))
                and re.search(self.pattern, record.getMessage()) is not None)

    def matches_line(self, line: str) -> bool:
        return self.is_line and re.fullmatch(self.pattern, line) is not None


#: NNCF's progress bar (nncf.common.logging.track_progress), as rich leaves it on a stream that is
#: not a terminal: "Statistics collection ━━━━ 100% 64/64 • 0:00:00 • 0:00:00"
_NNCF_BAR = r"[A-Z][\w ,.'()-]* ━+ +\d+% \d+/\d+ • \d+:\d\d:\d\d • (?:\d+:\d\d:\d\d|-:--:--)"

#: what torch 2.13, torchao 0.18, NNCF 3.4 and ONNX Runtime's calibrators print that says nothing
#: about a drift-edge run. Every entry is one exact message: an error, a warning of another text,
#: anything at ERROR level or a line of other words is never matched.
KNOWN_NOISE = (
    Noise("torchao's optional _C*.so kernels not loaded (CUDA / mxfp8 builds; the CPU int8 paths need none)",
          r"^Failed to load \S*torchao\S*_C\S*\.so\b", logger="torchao"),
    Noise("torch 2.13's FutureWarning on LeafSpec, raised inside torch itself",
          r"isinstance\(treespec, LeafSpec\)` is deprecated", category=FutureWarning),
    Noise("torch 2.13's deprecation of register_constant() on Enums, which torchao calls",
          r"is an Enum subclass and is now natively supported by torch\.compile", logger="torch.utils._pytree"),
    Noise("NNCF's calibration progress bars", _NNCF_BAR),
    Noise("ONNX Runtime's calibrator progress prints",
          r"Collecting tensor data and making histogram \.\.\.|Finding optimal threshold for each tensor using "
          r"'\w+' algorithm \.\.\.|Number of (?:tensors|histogram bins|quantized bins) : \d+"
          r"(?: \(The number may increase depends on the data it collects\))?|"
          r"Percentile : \([\d.]+,[\d.]+\)|Scenario : '\w+'\)"),
)


def known_noise(message: str, category: type | None = None, logger: str | None = None) -> Noise | None:
    """The :data:`KNOWN_NOISE` entry a warning (``category``), a WARNING-level log line of
    ``logger``, or (neither given) a line printed on stderr is, else None."""
    for n in KNOWN_NOISE:
        if category is not None:
            if n.matches_warning(message, category):
                return n
        elif logger is not None:
            if n.matches_record(logging.LogRecord(logger, logging.WARNING, "", 0, message, None, None)):
                return n
        elif n.matches_line(message.rstrip("\r\n")):
            return n
    return None


class _RecordFilter(logging.Filter):
    def __init__(self, owner: LibraryNoise):
        super().__init__()
        self.owner = owner

    def filter(self, record: logging.LogRecord) -> bool:
        n = next((n for n in KNOWN_NOISE if n.matches_record(record)), None)
        if n is None:
            return True
        self.owner.count(n)
        return False


class _LineFilter:
    """``sys.stderr`` while :class:`LibraryNoise` is on: complete lines that are known library
    noise are counted and dropped, everything else is written through at once. A partial line is
    held until its newline (rich flushes between a line and its newline), unless it draws in place
    (a carriage return or an escape sequence: a progress bar); what is held at the end of the
    ``with`` is written then. After the ``with`` it only passes through (a logging handler may
    still hold it)."""

    def __init__(self, stream, owner: LibraryNoise):
        self._stream, self._owner, self._buf, self.active = stream, owner, "", True

    def write(self, s):
        if not self.active or not isinstance(s, str):
            return self._stream.write(s)
        self._buf += s
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            n = known_noise(line)
            if n is None:
                self._stream.write(line + "\n")
            else:
                self._owner.count(n)
        if self._buf and ("\r" in self._buf or "\x1b" in self._buf):
            self._stream.write(self._buf)
            self._buf = ""
        return len(s)

    def flush(self):
        return self._stream.flush()   # a partial line waits for its newline (rich flushes before it)

    def close_filter(self):
        if self._buf:
            self._stream.write(self._buf)
            self._buf = ""
        self._stream.flush()
        self.active = False

    def __getattr__(self, name):
        return getattr(self._stream, name)


class LibraryNoise:
    """``with LibraryNoise() as noise: ...``: the :data:`KNOWN_NOISE` warnings, log lines and
    printed lines of this process are counted, not shown; everything else reaches stderr as before.
    ``noise.summary()`` is the one line that says what was hidden and why (None when nothing was).
    With ``DRIFT_EDGE_SHOW_LIBRARY_NOISE=1`` nothing is hidden. Output a library writes to file
    descriptor 2 from C, and child processes, are not covered (a bench worker's stderr is captured
    by the bench already)."""

    def __init__(self, show: bool | None = None):
        self.show = os.environ.get(SHOW_ENV, "") not in ("", "0") if show is None else show
        self.hidden: dict[str, int] = {}
        self._filter = _RecordFilter(self)
        self._loggers = sorted({n.logger for n in KNOWN_NOISE if n.logger})
        self._saved_showwarning = None
        self._stderr: _LineFilter | None = None

    def count(self, n: Noise) -> None:
        self.hidden[n.what] = self.hidden.get(n.what, 0) + 1

    def _showwarning(self, message, category, filename, lineno, file=None, line=None):
        n = known_noise(str(message), category=category)
        if n is None:
            return self._saved_showwarning(message, category, filename, lineno, file, line)
        self.count(n)
        return None

    def __enter__(self) -> LibraryNoise:
        if not self.show:
            import sys
            self._saved_showwarning = warnings.showwarning
            warnings.showwarning = self._showwarning
            for name in self._loggers:
                logging.getLogger(name).addFilter(self._filter)
            self._stderr = _LineFilter(sys.stderr, self)
            sys.stderr = self._stderr
        return self

    def __exit__(self, *exc) -> None:
        if self._saved_showwarning is None:
            return
        import sys
        if warnings.showwarning == self._showwarning:
            warnings.showwarning = self._saved_showwarning
        self._saved_showwarning = None
        for name in self._loggers:
            logging.getLogger(name).removeFilter(self._filter)
        self._stderr.close_filter()
        if sys.stderr is self._stderr:
            sys.stderr = self._stderr._stream
        self._stderr = None

    def summary(self) -> str | None:
        if not self.hidden:
            return None
        n = sum(self.hidden.values())
        parts = "; ".join(f"{what} x{k}" for what, k in self.hidden.items())
        return (f"hid {n} known library notice{'s' if n != 1 else ''} (harmless here): {parts}. "
                f"{SHOW_ENV}=1 shows them; every other warning and error is printed as it comes")
