"""Zero-phase Butterworth low-pass filtering in numpy: the design, the steady state, the filter.

Curation low-passes streams before resampling them and before cross-correlating forces; the
physics baseline low-passes joint velocities before differentiating them. Each did it with
``scipy.signal``, whose import costs over a second of CPU in every worker process that curates.
These three functions give the same numbers (to rounding) without it:

- :func:`butter_sos`: ``scipy.signal.butter(order, cutoff, fs=fs, output="sos")``: the analog
  Butterworth prototype, the cut-off prewarped, the bilinear transform, conjugate poles paired
  into second-order sections (each with its zeros at z = -1), sections ordered by pole radius
  (the pole pair nearest the unit circle last) and the gain on the first, set for unity gain at
  DC.
- :func:`sosfilt_zi`: ``scipy.signal.sosfilt_zi``: the per-section states (transposed direct
  form II) of the cascade's steady state under a unit step.
- :func:`sosfiltfilt`: ``scipy.signal.sosfiltfilt(sos, x, axis, padtype="odd", padlen)``:
  forward then backward, on an odd extension of the signal, each pass started from the steady
  state scaled by its first sample.

A pass does not loop over samples: the cascade is one linear state-space system, run in
blocks of ``BLOCK`` samples. Within a block the outputs are a lower-triangular Toeplitz matrix
of the impulse response times the block's inputs plus the block's starting state times the
free response, and the state at each block start comes from a prefix scan over the blocks
(log2 of their count numpy steps), so the work is a few matrix products over every channel at
once. Lives in ``schemas`` (numpy only) so curation and the estimators can share it without
importing each other.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

#: Samples per block of a filter pass (the Toeplitz block is BLOCK × BLOCK).
BLOCK = 64
#: Blocks whose outputs are computed in one product (their rows stay in cache).
CHUNK_BLOCKS = 256


def butter_sos(order: int, cutoff: float, *, fs: float = 2.0) -> F64:
    """Second-order sections ``(⌈order/2⌉, 6)``, rows ``b0 b1 b2 1 a1 a2``, of a digital
    Butterworth low-pass of ``order`` with its -3 dB point at ``cutoff``.

    ``cutoff`` is in the units of ``fs`` (the sample rate); the default ``fs = 2`` makes it a
    fraction of the Nyquist frequency, as in scipy. An odd order's real pole gets a first-order
    section (``b2 = a2 = 0``).
    """
    if order < 1:
        raise ValueError(f"Butterworth order must be at least 1, got {order}")
    wn = 2.0 * cutoff / fs
    if not 0.0 < wn < 1.0:
        raise ValueError(
            f"cut-off {cutoff} must lie between 0 and the Nyquist frequency {fs / 2} (fs = {fs})"
        )
    # Analog prototype poles on the unit circle's left half, cut-off prewarped (sample
    # rate 2 after normalisation, so the bilinear transform is s = 4 (z − 1)/(z + 1)).
    m = np.arange(-order + 1, order, 2)
    warped = 4.0 * np.tan(np.pi * wn / 2.0)
    analog = -np.exp(1j * np.pi * m / (2 * order)) * warped
    poles = (4.0 + analog) / (4.0 - analog)
    # Sections in order of pole radius, so the pole pair nearest the unit circle comes last;
    # an odd order's real pole (the one furthest inside) shares a section with a pole at 0.
    upper = poles[poles.imag > 0]
    section_poles = list(upper[np.argsort(np.abs(upper))])
    if order % 2:
        section_poles.insert(0, complex(poles[np.argmin(np.abs(poles.imag))].real))
    # Zeros: ``order`` at z = -1 (and one at 0 beside the extra pole), handed out as scipy's
    # ``zpk2sos`` pairs them: from the last section back, the zero nearest the section's pole,
    # then the nearest remaining one.
    spare = {-1.0: order, 0.0: order % 2}
    numerators: list[list[float]] = []
    for p in reversed(section_poles):
        chosen = []
        for _ in range(2):
            z = min((z for z, left in spare.items() if left), key=lambda z: abs(p - z))
            spare[z] -= 1
            chosen.append(z)
        numerators.insert(0, [1.0, -sum(chosen), chosen[0] * chosen[1]])
    rows = [
        [*num, 1.0, -2.0 * p.real, abs(p) ** 2] if p.imag else [*num, 1.0, -p.real, 0.0]
        for num, p in zip(numerators, section_poles, strict=True)
    ]
    sos = np.array(rows, dtype=np.float64)
    # Unity gain at DC: each section's gain there is sum(b) / sum(a).
    sos[0, :3] *= np.prod(sos[:, 3:].sum(axis=1)) / np.prod(sos[:, :3].sum(axis=1))
    return sos


def sosfilt_zi(sos: F64) -> F64:
    """States ``(sections, 2)`` of the cascade at rest under a unit step (each section's
    transposed-direct-form-II state, scaled by the DC gain of the sections before it)."""
    sos = np.asarray(sos, dtype=np.float64)
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for i, (b0, b1, b2, a0, a1, a2) in enumerate(sos / sos[:, 3:4]):
        c0, c1 = b1 - a1 * b0, b2 - a2 * b0
        z0 = (c0 + c1) / (a0 + a1 + a2)
        zi[i] = scale * z0, scale * (c1 - a2 * z0)
        scale *= (b0 + b1 + b2) / (a0 + a1 + a2)
    return zi


def default_padlen(sos: F64) -> int:
    """scipy's default extension of :func:`sosfiltfilt`: three times the cascade's taps,
    ``2·sections + 1`` less the trailing zero coefficients of first-order sections."""
    sos = np.asarray(sos)
    trailing = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * (2 * int(sos.shape[0]) + 1 - trailing)


def sosfiltfilt(sos: F64, x: npt.ArrayLike, axis: int = -1, padlen: int | None = None) -> F64:
    """Zero-phase filter of ``x`` along ``axis`` by the cascade ``sos``, forward and backward.

    ``x`` is extended at both ends by ``padlen`` samples of its odd reflection (``2·x[0] −
    x[padlen:0:-1]`` before, likewise after; default :func:`default_padlen`), each pass starts
    from :func:`sosfilt_zi` times its first input sample, and the extension is cut off again.
    Raises ValueError when ``x`` is not longer than ``padlen`` along ``axis``.
    """
    sos = np.asarray(sos, dtype=np.float64)
    data = np.asarray(x, dtype=np.float64)
    edge = default_padlen(sos) if padlen is None else int(padlen)
    n = data.shape[axis]
    if n <= edge:
        raise ValueError(
            f"The length of the input vector x must be greater than padlen, which is {edge}."
        )
    moved = np.moveaxis(data, axis, -1)
    rows = moved.reshape(-1, n)
    if edge > 0:
        head = 2.0 * rows[:, :1] - rows[:, edge:0:-1]
        tail = 2.0 * rows[:, -1:] - rows[:, -2 : -edge - 2 : -1]
        rows = np.concatenate([head, rows, tail], axis=1)
    system = _system(sos.tobytes(), sos.shape[0], BLOCK)
    zi = sosfilt_zi(sos).reshape(1, -1)
    y = _run(system, rows, rows[:, :1] * zi)
    y = _run(system, y[:, ::-1], y[:, -1:] * zi)[:, ::-1]
    if edge > 0:
        y = y[:, edge:-edge]
    return np.ascontiguousarray(np.moveaxis(y.reshape(moved.shape), -1, axis))


class _BlockSystem:
    """A cascade's state-space form run ``block`` samples at a time.

    ``response`` (block + states, block): the outputs' response to the block's inputs (the
    transposed lower-triangular Toeplitz matrix of the impulse response) stacked on their
    response to the block's starting state (the free response); ``drive`` (states, block):
    the end state's response to the inputs; ``step`` (states, states): the state carried over
    a whole block (the transition matrix to the power ``block``).
    """

    def __init__(self, a: F64, b: F64, c: F64, d: float, block: int) -> None:
        k = a.shape[0]
        free = np.empty((block, k))
        powers_b = np.empty((block, k))  # A^i·B
        row, col = c.copy(), b.copy()
        for i in range(block):
            free[i] = row
            powers_b[i] = col
            row = row @ a
            col = a @ col
        impulse = np.concatenate([[d], free[: block - 1] @ b])
        lag = np.arange(block)[:, None] - np.arange(block)[None, :]
        toeplitz = np.where(lag >= 0, impulse[np.clip(lag, 0, None)], 0.0)
        self.response = np.ascontiguousarray(np.vstack([toeplitz.T, free.T]))
        self.drive = np.ascontiguousarray(powers_b[::-1].T)
        self.step = np.linalg.matrix_power(a, block)
        self.block = block


@lru_cache(maxsize=32)
def _system(sos_bytes: bytes, sections: int, block: int) -> _BlockSystem:
    """The cascade (sections of transposed direct form II, in order) as one system
    ``s' = A·s + B·x``, ``y = C·s + D·x``, its state the sections' states in order."""
    sos = np.frombuffer(sos_bytes, dtype=np.float64).reshape(sections, 6)
    sos = sos / sos[:, 3:4]
    a = np.zeros((0, 0))
    b = np.zeros(0)
    c = np.zeros(0)
    d = 1.0
    for b0, b1, b2, _, a1, a2 in sos:
        ai = np.array([[-a1, 1.0], [-a2, 0.0]])
        bi = np.array([b1 - a1 * b0, b2 - a2 * b0])
        ci = np.array([1.0, 0.0])
        k = a.shape[0]
        grown = np.zeros((k + 2, k + 2))
        grown[:k, :k] = a
        grown[k:, :k] = np.outer(bi, c)
        grown[k:, k:] = ai
        a = grown
        b = np.concatenate([b, bi * d])
        c = np.concatenate([b0 * c, ci])
        d = b0 * d
    return _BlockSystem(a, b, c, d, block)


def _run(system: _BlockSystem, x: F64, state: F64) -> F64:
    """One forward pass of ``system`` along the rows of ``x`` (channels, n), each row from its
    row of ``state`` (channels, states)."""
    channels, n = x.shape
    block = system.block
    k = system.step.shape[0]
    full = n // block
    x = np.ascontiguousarray(x)
    blocked = x[:, : full * block].reshape(channels, full, block)
    # The states at the block starts (the last one the partial block's): S_0 = state,
    # S_j = step·S_(j−1) + drive_(j−1), drive_j the state block j's inputs add by its end. A
    # Hillis–Steele scan sums each start's terms step^(j−i)·V_i in log2(blocks) steps, every
    # channel at once (block-diagonal copies of the step), blocks first.
    starts = np.empty((full + 1, channels, k))
    starts[0] = state
    starts[1:] = (blocked @ system.drive.T).transpose(1, 0, 2)
    scan = starts.reshape(full + 1, channels * k)
    eye = np.eye(channels)
    power = system.step
    shift = 1
    while shift <= full:
        scan[shift:] += scan[:-shift] @ np.kron(eye, power.T)
        power = power @ power
        shift *= 2
    by_channel = starts.transpose(1, 0, 2)
    y = np.empty((channels, n))
    # Outputs: inputs through the Toeplitz block plus starting states through the free
    # response, as one product over [inputs | state] rows, a cache-sized run of blocks at once.
    for a in range(0, full, CHUNK_BLOCKS):
        b = min(a + CHUNK_BLOCKS, full)
        rows = np.concatenate([blocked[:, a:b], by_channel[:, a:b]], axis=2)
        y[:, a * block : b * block] = (rows @ system.response).reshape(channels, -1)
    tail = n - full * block
    if tail:
        y[:, full * block :] = (
            x[:, full * block :] @ system.response[:tail, :tail]
            + by_channel[:, full] @ system.response[block:, :tail]
        )
    return y
