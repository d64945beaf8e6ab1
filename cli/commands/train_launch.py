"""``acq train --nproc N``: start ``torchrun`` with N copies of the same ``acq train``.

The copies run ``python -m cli.commands.train_launch train ...`` (this module, which is
``acq`` itself) with every option the user gave except ``--nproc``; ``torch.distributed.run``
gives each its ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` and the rendezvous address, a
free loopback port chosen here (``--master-addr 127.0.0.1``): one machine, N processes.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from typer.core import TyperOption

#: Options that stay with the launching process.
_LAUNCHER_ONLY = frozenset({"nproc"})


def free_port() -> int:
    """A TCP port free on loopback right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


def command_args(params: Sequence[object], values: Mapping[str, object]) -> list[str]:
    """The command line that gives a command ``values`` again (unset options left out)."""
    out: list[str] = []
    for param in params:
        if not isinstance(param, TyperOption) or param.name in _LAUNCHER_ONLY:
            continue
        value = values.get(param.name or "")
        if value is None:
            continue
        opt = max(param.opts, key=len)  # the long spelling
        if param.is_flag:
            if value:
                out.append(opt)
            continue
        out += [opt, str(value)]
    return out


def torchrun_argv(nproc: int, args: Sequence[str], port: int) -> list[str]:
    """``python -m torch.distributed.run`` with ``nproc`` processes running ``acq train``."""
    return [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes=1",
        f"--nproc-per-node={nproc}",
        "--master-addr=127.0.0.1",
        f"--master-port={port}",
        "-m",
        "cli.commands.train_launch",
        "train",
        *args,
    ]


def launch(nproc: int, args: Sequence[str]) -> int:
    """Run ``acq train ARGS`` on ``nproc`` processes; their exit status (0 if all succeed)."""
    cwd = Path.cwd()
    return subprocess.run(torchrun_argv(nproc, args, free_port()), cwd=cwd, check=False).returncode


if __name__ == "__main__":
    from cli.app import main

    main()
