"""What ``acq inspect`` shows of a session file: ``summary`` (per-topic counts, rates, gaps,
the metadata) and ``plot`` (a one-page picture). Import the submodule you need; ``plot`` pulls
in matplotlib and OpenCV."""
