"""The live recorder's parts, one role a module; ``acquisition.recorder`` composes them into a
session (``Recorder``, ``record_session``).

- ``streams``: the recorder's bookkeeping of one device and the items its threads hand on;
- ``readers``: one thread a device, draining its driver into the writer's and encoders' queues;
- ``encoders``: the small pool that turns raw camera frames into PNG/JPEG;
- ``write_loop``: the one thread that owns the ``SessionWriter``, writing in log-time order;
- ``status``: the event log and each stream's rates, drops and silences (``/diagnostics``);
- ``session_setup``: what a session needs before it starts (its path, drivers, metadata);
- ``signals``: SIGTERM and Ctrl-C ending a session cleanly.

The ordering of the writer's output (``acquisition.reorder``) and the taps consumers read
(``acquisition.subscription``) are parts of the same pipeline, kept beside the recorder.
"""
