"""The ``acq`` commands, one module per command, named after it.

``cli/commands/NAME.py`` holds ``acq NAME`` and a ``register(app)`` that adds it to the app;
a command group (``acq bench loop-rate``) is one module named after the group, holding its
subcommands. A command whose name is a Python keyword gets a trailing underscore
(``acq import`` → ``import_.py``). ``cli/app.py`` lists every module, in the order ``acq
--help`` shows them. Library code that a command needs and that joins several stages lives
beside this package, not in it (``cli/demo/``: the demo's engine).

``record.py`` also holds ``acq fake`` and ``acq recover``, which share its device and session
helpers.
"""
