"""Acquisition: device drivers, their fakes, the simulated rig, the recorder and the session
writer (contract 1)."""
