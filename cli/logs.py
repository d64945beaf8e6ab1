"""Progress and log lines of the long commands, with or without a terminal.

On a terminal (format ``rich``) a long command draws its live display and library messages of
level WARNING and above are printed to stderr. Otherwise, when standard output is not a
terminal or with ``acq --log-format plain|json`` (or ``FORCEKIT_LOG_FORMAT``), it writes one
line per step, or per ``EVERY_S`` seconds within a long step, to standard output: what it is
doing, how far, the rate and the time left, and warnings; ``json`` writes each as one JSON
object. A command's final summary is printed as on a terminal, after the lines.

The library packages log through the standard ``logging`` module, one logger per module
(``logging.getLogger(__name__)``: ``estimators.train``, ``acquisition.recorder``, ...) and install
no handler: an application routes their messages as it likes. Only :func:`setup` (called by the
``acq`` application) installs one, on the packages' top-level loggers.

A command reports through :class:`Progress`, whichever the format::

    with logs.Progress("import", "bags", total=len(bags)) as progress:
        for bag in bags:
            progress.part(bag.name, done=k, total=n)   # within a step: a line every few s
            progress.step(bag.name, messages=m)        # a step finished: always a line
            progress.warning(f"{bag.name}: no camera topic")
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from datetime import UTC, datetime
from types import TracebackType
from typing import Any, Literal, Self, TextIO

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TaskID, TextColumn, TimeElapsedColumn
from rich.progress import Progress as RichProgress

LogFormat = Literal["rich", "plain", "json"]
#: What ``--log-format`` accepts; ``auto``: ``rich`` on a terminal, else ``plain``.
FORMATS = ("auto", "rich", "plain", "json")
#: The environment variable that sets the format (``--log-format`` wins; children inherit it).
ENV_VAR = "FORCEKIT_LOG_FORMAT"
#: The packages whose loggers the application's handler listens to.
PACKAGES = ("schemas", "acquisition", "dataset", "estimators", "cli", "forcekit_pytest")
#: At most one line per this many seconds within a step (per part), s.
EVERY_S = 5.0

#: The format ``setup`` chose, under key ``format``.
_chosen: dict[str, LogFormat] = {}


class LogFormatError(ValueError):
    """An unknown log format (names the option and the choices)."""


def resolve(fmt: str | None, stream: TextIO | None = None) -> LogFormat:
    """The format to use: ``fmt``, else ``$FORCEKIT_LOG_FORMAT``, else ``auto`` (``rich`` when
    ``stream``, default standard output, is a terminal, else ``plain``)."""
    choice = (fmt or os.environ.get(ENV_VAR) or "auto").strip().lower()
    if choice not in FORMATS:
        raise LogFormatError(f"--log-format {choice!r}: expected one of {', '.join(FORMATS)}")
    if choice == "auto":
        out = stream if stream is not None else sys.stdout
        isatty = getattr(out, "isatty", None)
        return "rich" if callable(isatty) and isatty() else "plain"
    return "rich" if choice == "rich" else "plain" if choice == "plain" else "json"


def current() -> LogFormat:
    """The format :func:`setup` chose (``resolve(None)`` when it was not called)."""
    return _chosen.get("format") or resolve(None)


def live() -> bool:
    """Whether commands draw live displays (the ``rich`` format)."""
    return current() == "rich"


class _Stdout:
    """Whatever ``sys.stdout`` is when a record is written (a test runner swaps it)."""

    def write(self, text: str) -> int:
        return sys.stdout.write(text)

    def flush(self) -> None:
        sys.stdout.flush()


class _Stderr(_Stdout):
    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


def _short(name: str) -> str:
    """``cli.simulate`` → ``simulate``; library loggers keep their module's name."""
    return name.removeprefix("cli.")


class PlainFormatter(logging.Formatter):
    """``HH:MM:SS NAME: message`` (``warning:`` before warnings)."""

    def format(self, record: logging.LogRecord) -> str:
        stamp = datetime.fromtimestamp(record.created).strftime("%H:%M:%S")
        level = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        text = f"{stamp} {_short(record.name)}: {level}{record.getMessage()}"
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time (UTC, ISO 8601), level, logger, message, and the
    record's ``fields`` (numbers as numbers: done, total, rate_per_s, eta_s, ...)."""

    def format(self, record: logging.LogRecord) -> str:
        body: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            body.update({k: v for k, v in fields.items() if k not in body})
        return json.dumps(body, default=str)


class _Handler(logging.StreamHandler):  # type: ignore[type-arg]
    """The application's handler (marked, so a second :func:`setup` replaces it)."""


def setup(fmt: str | None = None) -> LogFormat:
    """Choose the format (see :func:`resolve`) and install the application's handler on the
    packages' loggers: INFO lines to stdout (``plain``, ``json``), WARNING to stderr (``rich``).
    An explicit ``fmt`` is exported in ``$FORCEKIT_LOG_FORMAT`` for child ``acq`` processes."""
    resolved = resolve(fmt)
    _chosen["format"] = resolved
    if fmt:
        os.environ[ENV_VAR] = fmt
    if resolved == "rich":
        handler = _Handler(_Stderr())
        handler.setLevel(logging.WARNING)
        handler.setFormatter(PlainFormatter())
    else:
        handler = _Handler(_Stdout())
        handler.setLevel(logging.INFO)
        handler.setFormatter(JsonFormatter() if resolved == "json" else PlainFormatter())
    for name in PACKAGES:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if isinstance(h, _Handler)]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        if logger.level == logging.NOTSET or logger.level > logging.INFO:
            logger.setLevel(logging.INFO)
    return resolved


def reset() -> None:
    """Remove the application's handler and forget the chosen format (tests)."""
    _chosen.clear()
    for name in PACKAGES:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if isinstance(h, _Handler)]:
            logger.removeHandler(old)


def _duration(seconds: float) -> str:
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 90:
        return f"{seconds:.0f} s"
    minutes, secs = divmod(int(seconds), 60)
    return (
        f"{minutes} min {secs:02d} s" if minutes < 90 else f"{minutes // 60} h {minutes % 60} min"
    )


class Progress:
    """The progress of one long command: a live bar on a terminal, lines otherwise.

    ``what`` names the steps (``clips``, ``epochs``); ``total`` may come later
    (:meth:`set_total`). Lines go to the ``cli.COMMAND`` logger with fields ``event`` (``step``,
    ``part``, ``info``, ``warning``), ``done``, ``total``, ``unit``, ``rate_per_s``, ``eta_s``.
    """

    def __init__(
        self, command: str, what: str = "steps", total: int | None = None, every_s: float = EVERY_S
    ) -> None:
        self.command = command
        self.what = what
        self.total = total
        self.done = 0
        self.every_s = every_s
        self.log = logging.getLogger(f"cli.{command}")
        self._t0 = time.monotonic()
        self._last_part: dict[str, float] = {}
        self._rich: RichProgress | None = None
        self._task: TaskID | None = None
        self._parts: dict[str, TaskID] = {}

    def __enter__(self) -> Self:
        self._t0 = time.monotonic()
        if live():
            self._rich = RichProgress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[note]}"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
            )
            self._rich.start()
            self._task = self._rich.add_task(self.command, total=self.total, note="")
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._rich is not None:
            self._rich.stop()
            self._rich = None

    @property
    def elapsed_s(self) -> float:
        """Seconds since the command's progress started."""
        return time.monotonic() - self._t0

    def set_total(self, total: int | None) -> None:
        """The number of steps, once known."""
        self.total = total
        if self._rich is not None and self._task is not None:
            self._rich.update(self._task, total=total)

    def _emit(self, level: int, message: str, fields: dict[str, Any]) -> None:
        if self._rich is not None:
            if level >= logging.WARNING:
                self._rich.console.print(f"[bold yellow]warning:[/bold yellow] {message}")
            elif fields.get("event") == "info":
                self._rich.console.print(f"  {message}")
            return
        self.log.log(level, message, extra={"fields": fields})

    def step(self, note: str = "", n: int = 1, detail: str = "", **fields: Any) -> None:
        """``n`` steps finished (``note``: which; ``detail``: what came of it, a line of its
        own above a live bar; ``fields``: figures for the JSON line)."""
        self.done += n
        self._last_part.pop(note, None)
        if self._rich is not None and self._task is not None:
            part = self._parts.pop(note, None)
            if part is not None:
                self._rich.remove_task(part)
            if detail:
                self._rich.console.print(f"  {note}: {detail}")
            self._rich.update(self._task, advance=n, note=note)
            return
        elapsed = self.elapsed_s
        rate = self.done / elapsed if elapsed > 0 else 0.0
        of = f"/{self.total}" if self.total is not None else ""
        text = f"{self.done}{of} {self.what}"
        if self.total:
            text += f" ({100 * self.done / self.total:.0f}%)"
        text += f", {_duration(elapsed)}"
        eta = None
        if self.total is not None and rate > 0 and self.done < self.total:
            eta = (self.total - self.done) / rate
            text += f", ~{_duration(eta)} left"
        text += (f": {note}" if note else "") + (f": {detail}" if detail else "")
        body = {
            "event": "step",
            "done": self.done,
            "total": self.total,
            "unit": self.what,
            "elapsed_s": round(elapsed, 3),
            "rate_per_s": round(rate, 4),
            "eta_s": None if eta is None else round(eta, 1),
            "note": note,
            "detail": detail,
            **fields,
        }
        self._emit(logging.INFO, text, body)

    def part(self, key: str, done: int, total: int | None, unit: str = "", **fields: Any) -> None:
        """Progress within the step ``key`` (``done`` of ``total`` ``unit``): a live sub-bar, or
        a line at most every ``every_s`` seconds per ``key`` (``fields``: for the JSON line)."""
        if self._rich is not None:
            task = self._parts.get(key)
            if task is None:
                task = self._parts[key] = self._rich.add_task(key, total=total, note="")
            self._rich.update(task, completed=done, total=total)
            return
        now = time.monotonic()
        first = self._last_part.setdefault(key, now)
        if now - first < self.every_s:
            return
        self._last_part[key] = now
        of = f"/{total}" if total is not None else ""
        pct = f" ({100 * done / total:.0f}%)" if total else ""
        text = f"{key}: {done}{of} {unit}{pct}".rstrip()
        body = {"event": "part", "part": key, "done": done, "total": total, "unit": unit}
        self._emit(logging.INFO, text, {**body, **fields})

    def info(self, message: str, **fields: Any) -> None:
        """A line about what is happening (printed above the bar on a terminal)."""
        self._emit(logging.INFO, message, {"event": "info", **fields})

    def warning(self, message: str, **fields: Any) -> None:
        """A warning (always shown)."""
        self._emit(logging.WARNING, message, {"event": "warning", **fields})
