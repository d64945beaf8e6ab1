"""A one-page picture of a session: force, a few state channels, and one camera frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sessions.reader import SessionReader


def plot_session(path: Path, out_png: Path, *, frame: int | None = None) -> Path:
    """Draw the session at ``path`` into ``out_png``; ``frame`` defaults to the middle one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with SessionReader(path) as reader:
        arrays = reader.read_arrays(images=True)
        clip = reader.info.clip.name
    t0 = int(arrays.force.log_time_ns[0]) if len(arrays.force.log_time_ns) else 0

    def secs(ns: np.ndarray) -> np.ndarray:
        return (ns.astype(np.int64) - t0) / 1e9

    fig = plt.figure(figsize=(12, 8), constrained_layout=True)
    grid = fig.add_gridspec(3, 2)
    ax_f = fig.add_subplot(grid[0, 0])
    for k, axis in enumerate("xyz"):
        ax_f.plot(
            secs(arrays.force.log_time_ns), arrays.force.force_n[:, k], lw=0.6, label=f"f{axis}"
        )
    ax_f.set(title="force sensor (sensor frame)", xlabel="s", ylabel="N")
    ax_f.legend(loc="upper right", fontsize=7)

    ax_d = fig.add_subplot(grid[1, 0], sharex=ax_f)
    for k, axis in enumerate("xyz"):
        ax_d.plot(
            secs(arrays.psm_wrench.log_time_ns),
            arrays.psm_wrench.force_n[:, k],
            lw=0.6,
            label=f"f{axis}",
        )
    ax_d.set(title="dVRK wrench estimate (body frame)", xlabel="s", ylabel="N")
    ax_d.legend(loc="upper right", fontsize=7)

    ax_j = fig.add_subplot(grid[2, 0], sharex=ax_f)
    js = arrays.measured_js
    ax_j.plot(secs(js.log_time_ns), js.position[:, 2] * 1000, lw=0.8, label="insertion (mm)")
    ax_j2 = ax_j.twinx()
    ax_j2.plot(
        secs(js.log_time_ns), js.effort[:, 2], lw=0.6, color="tab:red", label="insertion effort (N)"
    )
    ax_j.set(title="insertion joint", xlabel="s", ylabel="mm")
    ax_j2.set_ylabel("N")

    ax_i = fig.add_subplot(grid[:, 1])
    cam = arrays.camera
    if cam.images:
        i = len(cam.images) // 2 if frame is None else min(max(frame, 0), len(cam.images) - 1)
        img = cv2.imdecode(np.frombuffer(cam.images[i], np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            ax_i.imshow(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        ax_i.set_title(f"camera frame {int(cam.frame_index[i])}")
    ax_i.axis("off")
    fig.suptitle(clip)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png
