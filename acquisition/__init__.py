"""Acquisition: device drivers, their fakes, the simulated rig and the recorder, which writes
through ``sessions.writer``."""
