"""End-to-end check of the ROS bag importer on the whole simulated paper preset.

Simulates the study's 42 clips (JPEG frames, as the study's bags carry), writes each session as
a study-layout ROS 1 bag (dVRK 1.7 names, arm PSM2, the force publisher's zero stamps, named
``C_M1_T1_3.bag`` as the study names them) and as a CRTK ROS 2 MCAP bag (dVRK 2.x names, arm
PSM1), imports both sets with ``acq import rosbag``'s code, and curates and verifies all three
(originals, study import, CRTK import) with the paper preset's manifest. Then, split by split,
the curated rows must be the same frames with the same quality flags, the state equal to float32
rounding and the force within the tolerance the missing force clock explains (study bags only:
their force is timed by receive times: 0.02 N, as
``tests/acquisition/importers/test_rosbag_pipeline.py`` explains, plus the force's change to the
neighbouring frames where a delivery spike of several ms shifted the receive times; and the
force's quality flags may differ where such a spike opened a gap in receive times). Frames are
curated whole (a study bag has no crop box) from the same JPEG bytes, so the images are equal.

Run from the repository root (about three minutes on two cores)::

    .venv/bin/python -P scripts/check_paper_bags.py [--clip-seconds 5] [--size 160x90] [--keep DIR]

Exits 1 and names the split and column on a mismatch.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acquisition.importers.export import STUDY_LAYOUT, BagLayout, export_session
from acquisition.importers.rosbag_import import ImportOptions, import_bags
from acquisition.simulate import plan_jobs, preset_clips, simulate_sessions
from dataset.curate import curate_dataset
from dataset.manifest import build_manifest, preset_rules, write_manifest
from dataset.shards import read_split
from dataset.verify import verify_dataset
from schemas.conditions import ClipName
from schemas.dataset import CurationParameters, QualityFlag
from schemas.manifest import Split

#: dVRK 2.x: ROS 2 MCAP, CRTK names, every stamp kept.
CRTK = BagLayout(layout="crtk", storage="mcap", arm="PSM1", custom_session=False)
#: Largest curated force difference (N) allowed for bags without a force clock.
FORCE_TOL_NO_CLOCK_N = 0.02
#: Largest curated state or force difference where every clock is kept (float32 rounding).
TOL = 1e-5


def study_bag_name(clip: ClipName) -> str:
    """The study's bag name of ``clip``: the index not zero-padded (``C_M1_T1_3.bag``)."""
    return f"{clip.configuration.value}_{clip.material.value}_{clip.tool.value}_{clip.index}.bag"


def curate(sessions: Path, out: Path, params: CurationParameters, workers: int) -> Path:
    """Paper-preset manifest of ``sessions``, curated into ``out`` and verified."""
    built = build_manifest(sessions, preset_rules("paper"), preset="paper")
    manifest = write_manifest(built.manifest, out.parent / f"{out.name}-manifest.json")
    # Bags carry no camera latency (a rig constant the curator knows): all curated without one.
    curate_dataset(manifest, out, params, workers=workers, camera_latency_s=0.0)
    report = verify_dataset(out)
    if not report.ok:
        raise SystemExit(f"{out}: verify failed:\n{report}")
    return out


def columns(root: Path, split: Split) -> dict[str, np.ndarray]:
    t = read_split(root, split, ["clip", "frame_index", "state", "force", "flags", "image"])
    return {
        "clip": np.array(t["clip"].to_pylist()),
        "frame_index": np.array(t["frame_index"].to_pylist(), dtype=np.int64),
        "state": np.array(t["state"].to_pylist(), dtype=np.float64),
        "force": np.array(t["force"].to_pylist(), dtype=np.float64),
        "flags": np.array(t["flags"].to_pylist(), dtype=np.int64),
        "image": np.array([hashlib.sha256(v["bytes"]).hexdigest() for v in t["image"].to_pylist()]),
    }


def frame_step(force: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Per row, the larger change of the force (N, any axis) to its neighbouring frames of the
    same clip: what a timing error of up to one frame period can move the curated force by."""
    step = np.zeros(len(force))
    if len(force) > 1:
        d = np.abs(np.diff(force, axis=0)).max(axis=1)
        d[clip[1:] != clip[:-1]] = 0.0
        step[1:] = d
        step[:-1] = np.maximum(step[:-1], d)
    return step


def compare(
    name: str, original: Path, imported: Path, force_tol_n: float, force_bits: int = 0
) -> list[str]:
    """Lines of the comparison table; raises SystemExit on the first mismatch.

    ``force_tol_n`` above float rounding means the bag has no force clock: each row's force
    may then differ by that much plus its change to the neighbouring frames (a delivery spike
    of several ms shifts the receive times the force is timed by; where the force changes
    fast, at a press or a release, that moves the curated force). ``force_bits``:
    the quality flags allowed to differ (those of the force stream, for bags without a force
    clock: a delivery spike opens a gap in receive times that the device clock did not have)."""
    lines = []
    for split in Split:
        a, b = columns(original, split), columns(imported, split)
        if len(a["clip"]) != len(b["clip"]):
            raise SystemExit(f"{name} {split}: {len(b['clip'])} rows, originals {len(a['clip'])}")
        for key in ("clip", "frame_index", "image"):
            if not np.array_equal(a[key], b[key]):
                raise SystemExit(f"{name} {split}: column {key} differs from the originals'")
        differ = a["flags"] != b["flags"]
        if np.any((a["flags"] ^ b["flags"]) & ~force_bits):
            raise SystemExit(f"{name} {split}: quality flags differ beyond {force_bits:#x}")
        ds = float(np.abs(a["state"] - b["state"]).max(initial=0.0))
        if ds > TOL * max(1.0, float(np.abs(a["state"]).max(initial=0.0))):
            raise SystemExit(f"{name} {split}: state differs by up to {ds:.3g}")
        dforce = np.abs(a["force"] - b["force"]).max(axis=1, initial=0.0)
        bound = np.full(len(dforce), force_tol_n)
        if force_tol_n > TOL:
            bound += frame_step(a["force"], a["clip"])
        worst = int(np.argmax(dforce - bound)) if len(dforce) else 0
        if len(dforce) and dforce[worst] > bound[worst]:
            raise SystemExit(
                f"{name} {split}: {a['clip'][worst]} frame {a['frame_index'][worst]}: force "
                f"differs by {dforce[worst]:.3g} N, more than timing explains ({bound[worst]:.3g})"
            )
        clips = len(set(a["clip"].tolist()))
        lines.append(
            f"  {name:6s} {split.value:12s} {clips:3d} clips {len(a['clip']):5d} rows  "
            f"max |Δstate| {ds:.1e}  max |Δforce| {dforce.max(initial=0.0):.1e} N "
            f"({int((dforce > force_tol_n).sum())} rows over {force_tol_n:g} N)  "
            f"force flags differ on {int(differ.sum())} rows"
        )
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--clip-seconds", type=float, default=5.0, help="> 3: the test splits trim 90 frames."
    )
    ap.add_argument("--size", default="160x90", help="Simulated frame size, WxH.")
    ap.add_argument("--curate-size", type=int, default=32, help="Curated image side, px.")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="Work here (must not exist) and keep it.")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    # Whole frames: a study bag carries no crop box (the curator would give ``--crop``), and
    # the check compares images curated from the same JPEG bytes.
    params = CurationParameters(size=args.curate_size, no_crop=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        if args.keep is not None:
            root.mkdir(parents=True)
        t0 = time.monotonic()
        clips = preset_clips("paper")
        jobs = plan_jobs(
            clips,
            root / "sessions",
            seed=0,
            clip_seconds=args.clip_seconds,
            size=(width, height),
            encoding="jpeg",
        )
        simulate_sessions(jobs, workers=args.workers)
        t1 = time.monotonic()
        sessions = sorted((root / "sessions").glob("*.mcap"))
        for s in sessions:
            clip = ClipName.parse(s.stem)
            export_session(s, root / "bags-study" / study_bag_name(clip), STUDY_LAYOUT)
            export_session(s, root / "bags-crtk" / s.stem, CRTK)
        t2 = time.monotonic()
        import_bags(
            [root / "bags-study"],
            root / "imported-study",
            ImportOptions(profile="study"),
            workers=args.workers,
        )
        import_bags(
            [root / "bags-crtk"],
            root / "imported-crtk",
            ImportOptions(profile="crtk"),
            workers=args.workers,
        )
        t3 = time.monotonic()
        original = curate(root / "sessions", root / "dataset", params, args.workers)
        study = curate(root / "imported-study", root / "dataset-study", params, args.workers)
        crtk = curate(root / "imported-crtk", root / "dataset-crtk", params, args.workers)
        t4 = time.monotonic()
        force_bits = QualityFlag.FORCE_GAP | QualityFlag.FORCE_UNCOVERED
        lines = compare("study", original, study, FORCE_TOL_NO_CLOCK_N, force_bits)
        lines += compare("crtk", original, crtk, TOL)
        print(
            f"paper preset: {len(sessions)} clips of {args.clip_seconds:g} s at {args.size}; "
            f"simulate {t1 - t0:.0f} s, bags {t2 - t1:.0f} s, import {t3 - t2:.0f} s, "
            f"curate + verify x3 {t4 - t3:.0f} s"
        )
        print("\n".join(lines))
        print("OK: study-layout ROS 1 and CRTK ROS 2 bags curate like their sessions")


if __name__ == "__main__":
    main()
