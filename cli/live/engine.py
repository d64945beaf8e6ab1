"""The live estimator: the recorder's received samples in, one force estimate per camera frame
it has time for out, written into the session as ``/estimate/wrench``.

It runs on its own thread, off the recording path: it reads a drop-oldest subscription
(``Recorder.subscribe("received")``), so however slow the model is the recorder never waits
for it. Each turn it takes every batch waiting: samples go into :class:`LiveState`, frames
replace the pending one (a replaced frame is *skipped* and counted), so after a slow estimate
it goes straight to the newest frame. A pending frame is estimated once every PSM stream has a
sample at or after the frame's instant, or once ``state_delay_s`` has passed since the frame
arrived (the state is then held at the latest samples: the bound on waiting for the future).
Latency is measured from the frame's arrival (its receive time) to the estimate.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from acquisition.drivers.base import Frame, Sample
from acquisition.recorder import Recorder
from acquisition.recording.encoders import lower_thread_priority
from acquisition.subscription import Item, Subscription
from cli.live.state import LiveState
from schemas import topics
from schemas.messages import EstimatorStatus, ForceEstimate

F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]
#: A predictor: (frame BGR uint8 (H, W, 3), raw state (54,)) → force (3,) N.
Predict = Callable[[U8, F32], F32]

#: Default bound on waiting for a robot sample after a frame's instant, s (two PSM periods).
STATE_DELAY_S = 0.010
#: How much nicer than the recorder's readers and writer the estimator runs (its encoders run
#: 5 nicer): on a machine short of CPU, estimates are skipped before anything recorded is lost.
ESTIMATOR_NICENESS = 10
#: How long the thread waits for input per turn when idle, s.
POLL_S = 0.05
#: Batches the subscription holds before dropping the oldest (a few seconds of every stream).
SUBSCRIPTION_BATCHES = 8192


@dataclass
class ErrorTally:
    """Running error of the estimates against the sensor, N (per axis RMSE, and the last)."""

    count: int = 0
    sum_sq: F32 = field(default_factory=lambda: np.zeros(3, np.float32))
    last_estimate_n: F32 | None = None
    last_sensor_n: F32 | None = None

    def add(self, estimate_n: F32, sensor_n: F32 | None) -> None:
        """Count one estimate (its error only when a sensor reading is there)."""
        self.last_estimate_n = estimate_n
        self.last_sensor_n = sensor_n
        if sensor_n is not None:
            self.count += 1
            self.sum_sq += (estimate_n - sensor_n) ** 2

    @property
    def rmse_n(self) -> F32 | None:
        """Per-axis RMSE so far, N (None before any sensor reading)."""
        if self.count == 0:
            return None
        return np.asarray(np.sqrt(self.sum_sq / self.count), np.float32)


class LiveEstimator:
    """One session's live estimation; ``attach`` it to ``record_session``.

    ``predict``: the online predictor; ``model``: its label in the messages; ``prepare_state``:
    applied to each raw state before ``predict`` (the run's ablation).
    """

    def __init__(
        self,
        predict: Predict,
        *,
        model: str,
        runtime: str,
        state_delay_s: float = STATE_DELAY_S,
        prepare_state: Callable[[F32], F32] | None = None,
        niceness: int = ESTIMATOR_NICENESS,
    ) -> None:
        self.predict = predict
        self.model = model
        self.runtime = runtime
        self.state_delay_s = state_delay_s
        self.prepare_state = prepare_state
        self.niceness = niceness
        self.frames = 0
        self.estimated = 0
        self.skipped = 0
        self.held = 0
        self.unpublished = 0
        self.latencies_s: list[float] = []
        self.errors = ErrorTally()
        self.failure: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sub: Subscription[Item] | None = None
        self._recorder: Recorder | None = None
        self._state: LiveState | None = None

    # -- wiring -------------------------------------------------------------------------------
    @contextmanager
    def attach(self, recorder: Recorder) -> Iterator[LiveEstimator]:
        """Subscribe to ``recorder`` (before it starts), run while it records, stop before its
        last message (``Recorder.before_end``) so the last estimate reaches the file."""
        self._recorder = recorder
        self._state = LiveState(recorder.info)
        self._sub = recorder.subscribe("received", SUBSCRIPTION_BATCHES)
        recorder.before_end(self.stop)
        recorder.set_estimator_status(self.status)
        self._thread = threading.Thread(target=self._loop, name="live-estimator", daemon=True)
        self._thread.start()
        try:
            yield self
        finally:
            self.stop()

    def stop(self) -> None:
        """Finish the frame in hand and the batches waiting, then end the thread (idempotent)."""
        self._stop.set()
        if self._sub is not None:
            self._sub.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()

    # -- counters ---------------------------------------------------------------------------
    def latency_percentiles_s(self) -> tuple[float | None, float | None]:
        """(p50, p99) of frame arrival → estimate, s (None before the first estimate)."""
        with self._lock:
            lat = np.asarray(self.latencies_s, np.float64)
        if lat.size == 0:
            return None, None
        p50, p99 = np.percentile(lat, [50.0, 99.0])
        return float(p50), float(p99)

    def status(self) -> EstimatorStatus:
        """The counters now (what ``/diagnostics`` carries)."""
        p50, p99 = self.latency_percentiles_s()
        return EstimatorStatus(
            model=self.model,
            runtime=self.runtime,
            frames=self.frames,
            estimated=self.estimated,
            skipped=self.skipped,
            held=self.held,
            latency_p50_s=p50,
            latency_p99_s=p99,
            state_delay_s=self.state_delay_s,
        )

    @property
    def dropped_batches(self) -> int:
        """Batches the subscription dropped because this estimator fell behind."""
        return self._sub.dropped_batches if self._sub is not None else 0

    # -- the thread -------------------------------------------------------------------------
    def _loop(self) -> None:
        sub, state = self._sub, self._state
        if sub is None or state is None:
            return
        lower_thread_priority(self.niceness)
        pending: tuple[Frame, float] | None = None
        skipped_since = 0
        while True:
            wait = POLL_S
            if pending is not None:
                due = pending[0].host_time_ns / 1e9 + self.state_delay_s
                wait = max(0.0, min(wait, due - self._now_s()))
            batches = sub.take(wait)
            for batch in batches:
                for item in batch:
                    if isinstance(item, Sample):
                        state.add_sample(item)
                    elif isinstance(item, Frame):
                        self.frames += 1
                        if pending is not None:
                            self.skipped += 1
                            skipped_since += 1
                        pending = (item, state.frame_time_s(item))
            ending = self._stop.is_set() and (sub.closed or not batches)
            if pending is not None:
                frame, t_s = pending
                waited = self._now_s() - frame.host_time_ns / 1e9
                if ending or state.covered(t_s) or waited >= self.state_delay_s:
                    self._estimate(frame, t_s, state, skipped_since)
                    pending, skipped_since = None, 0
            if ending and not batches:
                return

    def _now_s(self) -> float:
        """The recorder's host clock (UNIX s, monotonic), the clock frames are stamped with."""
        return self._recorder.clock.now_ns() / 1e9 if self._recorder is not None else 0.0

    def _estimate(self, frame: Frame, t_s: float, state: LiveState, skipped: int) -> None:
        recorder = self._recorder
        if recorder is None:
            return
        raw, held = state.state_at(t_s)
        x = self.prepare_state(raw) if self.prepare_state is not None else raw
        try:
            force = np.asarray(self.predict(frame.image, x), np.float32)
        except Exception as exc:  # a model failure ends estimation, never the recording
            if self.failure is None:
                self.failure = f"estimation stopped: {exc}"
                self._stop.set()
            return
        now_ns = recorder.clock.now_ns()
        latency_s = max((now_ns - frame.host_time_ns) / 1e9, 0.0)
        sensor = state.sensor_at(t_s)
        message = ForceEstimate(
            frame_index=frame.frame_index,
            frame_log_time_ns=frame.host_time_ns,
            frame_time_s=t_s,
            model=self.model,
            force_n=[float(v) for v in force],
            latency_s=latency_s,
            skipped_before=skipped,
            state_held=held,
            sensor_force_n=None if sensor is None else [float(v) for v in sensor],
        )
        if not recorder.publish(topics.ESTIMATE, message, now_ns, frame.frame_index):
            self.unpublished += 1
        with self._lock:
            self.estimated += 1
            self.held += int(held)
            self.latencies_s.append(latency_s)
            self.errors.add(force, sensor)
