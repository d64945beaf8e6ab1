"""What every device fake shares: started and stopped by hand or as a context manager.

A fake serves on loopback (or a virtual bus) from background threads; ``start`` binds and
starts them and returns the fake, ``stop`` joins them and releases every socket and is safe to
call twice (``close`` is the same). ``with Fake(...) as fake:`` does both.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self


class DeviceFake:
    """Lifecycle of a device fake; subclasses give ``start`` and ``stop``."""

    def start(self) -> Self:
        """Start serving; returns ``self``. Starting a started fake does nothing."""
        raise NotImplementedError

    def stop(self) -> None:
        """Stop serving and release everything; idempotent."""
        raise NotImplementedError

    def close(self) -> None:
        """The same as :meth:`stop`."""
        self.stop()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
