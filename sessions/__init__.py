"""Session files (``docs/session-file.md``): the one writer, the one reader with its columnar
arrays, the salvage scan that both the reader and recovery use on damaged files, recovery, and
inspection.

Import the submodules you need (``sessions.writer``, ``sessions.reader``, ``sessions.recover``,
``sessions.inspect.summary``); this package imports nothing heavy by itself. It depends on
``schemas`` alone.
"""

from sessions.errors import SessionError

__all__ = ["SessionError"]
