"""``acq live``: the recorder's samples joined to a trained run's online predictor.

``state`` reads the robot state at a frame's instant from the samples received so far;
``engine`` runs the predictor per frame on its own thread and writes ``/estimate/wrench``;
``predictor`` turns a run directory into that predictor; ``display`` is the live panel.
"""
