"""Procedural textures of the simulated rig's scene: the tissue, the drape and the platform.

Every texture is a pure function of its arguments (its random generator is seeded from them), so
the same material always looks like the same physical sample, clip after clip, as on the real
rig. Textures are float32 BGR in [0, 1] (albedo: the colour before lighting), cached and returned
read-only.
"""

from __future__ import annotations

import zlib
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.rig import TISSUE_LENGTH_M, TISSUE_WIDTH_M
from schemas.conditions import Material

F32 = npt.NDArray[np.float32]

#: Texels per metre of the master tissue texture (6 per mm); a camera resamples it to its scale.
MASTER_TEXELS_PER_M = 6000.0

#: Base albedo (B, G, R in [0, 1]) of each material: a pale flesh-pink skin pad for M1, and
#: DragonSkin 10 dyed a deep red for M2.
_BASE_BGR: dict[Material, tuple[float, float, float]] = {
    Material.M1: (0.66, 0.70, 0.93),
    Material.M2: (0.16, 0.15, 0.74),
}


def _rng(*parts: str) -> np.random.Generator:
    """A generator seeded from text, stable across runs and Python versions."""
    return np.random.default_rng([zlib.crc32(p.encode()) for p in parts])


def smooth_noise(
    rng: np.random.Generator, height: int, width: int, cell_px: float, octaves: int = 1
) -> F32:
    """Band-limited noise of unit-ish amplitude with features about ``cell_px`` texels apart.

    Several octaves (each half the cell, half the amplitude) give a fractal mottle.
    """
    out = np.zeros((height, width), np.float32)
    amplitude = 1.0
    cell = cell_px
    total = 0.0
    for _ in range(octaves):
        gh = max(2, round(height / cell) + 2)
        gw = max(2, round(width / cell) + 2)
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        out += amplitude * cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC)
        total += amplitude**2
        amplitude *= 0.5
        cell = max(1.5, cell / 2.0)
    out /= np.float32(np.sqrt(total))
    return out


def _pores(rng: np.random.Generator, height: int, width: int, per_mm2: float, tpm: float) -> F32:
    """Small dark pits: sparse impulses blurred to pores of about 0.1-0.3 mm."""
    area_mm2 = (height / tpm) * (width / tpm)
    count = int(per_mm2 * area_mm2)
    field = np.zeros((height, width), np.float32)
    rows = rng.integers(0, height, count)
    cols = rng.integers(0, width, count)
    np.add.at(field, (rows, cols), rng.uniform(0.4, 1.0, count).astype(np.float32))
    sigma_px = 0.08 * tpm  # about 0.08 mm
    blurred = np.asarray(cv2.GaussianBlur(field, (0, 0), sigma_px), np.float32)
    peak = float(np.percentile(blurred[blurred > 0], 99.5)) if np.any(blurred > 0) else 1.0
    out: F32 = np.clip(blurred / max(peak, 1e-6), 0.0, 1.0).astype(np.float32)
    return out


def _creases(rng: np.random.Generator, height: int, width: int, tpm: float) -> F32:
    """Faint skin-like creases: short strokes in two dominant directions."""
    canvas = np.zeros((height, width), np.uint8)
    count = int(0.25 * (height / tpm) * (width / tpm))
    for angle in (0.55, 2.1):
        n = count // 2
        cx = rng.uniform(0, width, n)
        cy = rng.uniform(0, height, n)
        ang = angle + rng.normal(0.0, 0.18, n)
        length = rng.uniform(1.0, 4.0, n) * tpm
        dx = np.cos(ang) * length / 2
        dy = np.sin(ang) * length / 2
        for i in range(n):
            p0 = (round(cx[i] - dx[i]), round(cy[i] - dy[i]))
            p1 = (round(cx[i] + dx[i]), round(cy[i] + dy[i]))
            cv2.line(canvas, p0, p1, int(rng.integers(60, 200)), 1, cv2.LINE_AA)
    out = canvas.astype(np.float32) / 255.0
    return np.asarray(cv2.GaussianBlur(out, (0, 0), 0.05 * tpm + 0.3), np.float32)


def _blemishes(rng: np.random.Generator, height: int, width: int, tpm: float, count: int) -> F32:
    """Signed patches (dye spots, bubbles, scuffs) of 1-6 mm, soft-edged, in [-1, 1]."""
    canvas = np.zeros((height, width), np.float32)
    for _ in range(count):
        centre = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
        axes = (
            max(1, int(rng.uniform(0.5, 3.0) * tpm)),
            max(1, int(rng.uniform(0.4, 1.8) * tpm)),
        )
        sign = 1.0 if rng.uniform() < 0.35 else -1.0
        cv2.ellipse(
            canvas, centre, axes, float(rng.uniform(0, 180)), 0, 360, sign * rng.uniform(0.4, 1), -1
        )
    blurred = np.asarray(cv2.GaussianBlur(canvas, (0, 0), 0.6 * tpm), np.float32)
    mottle = 0.6 + 0.4 * smooth_noise(rng, height, width, 0.8 * tpm)
    return np.clip(blurred * mottle, -1.0, 1.0)


@lru_cache(maxsize=4)
def _master_tissue(material: Material) -> F32:
    tpm = MASTER_TEXELS_PER_M / 1000.0  # texels per mm
    height = round(TISSUE_WIDTH_M * MASTER_TEXELS_PER_M)
    width = round(TISSUE_LENGTH_M * MASTER_TEXELS_PER_M)
    rng = _rng("tissue", material.value)
    base = np.array(_BASE_BGR[material], np.float32)

    luminance = np.ones((height, width), np.float32)
    luminance += 0.025 * smooth_noise(rng, height, width, 12 * tpm, octaves=5)
    hue = smooth_noise(rng, height, width, 8 * tpm, octaves=3)
    if material is Material.M1:
        luminance -= 0.30 * _pores(rng, height, width, per_mm2=2.5, tpm=tpm)
        luminance -= 0.10 * _creases(rng, height, width, tpm)
        blem = _blemishes(rng, height, width, tpm, count=14)
        luminance += 0.12 * blem
        hue_gain = 0.04
    else:
        # Cast, dyed silicone: uneven dye, a few bubbles, fewer and finer pits.
        # Swirls where the dye mixed unevenly into the silicone before it cured.
        luminance += 0.03 * smooth_noise(rng, height, width, 5.0 * tpm, octaves=3)
        luminance -= 0.22 * _pores(rng, height, width, per_mm2=0.8, tpm=tpm)
        blem = _blemishes(rng, height, width, tpm, count=10)
        luminance += 0.15 * blem
        hue_gain = 0.06

    tex = np.empty((height, width, 3), np.float32)
    tex[..., 0] = base[0] * (1.0 - hue_gain * hue)
    tex[..., 1] = base[1] * (1.0 - 0.5 * hue_gain * hue)
    tex[..., 2] = base[2] * (1.0 + 0.5 * hue_gain * hue)
    tex *= luminance[..., None]
    np.clip(tex, 0.0, 1.0, out=tex)
    tex.setflags(write=False)
    return tex


@lru_cache(maxsize=16)
def tissue_albedo(material: Material, texels_per_m: float) -> F32:
    """The tissue's albedo texture at ``texels_per_m``: rows along stage y, columns along x.

    Texel (row i, column j) covers stage x in ``[j, j + 1) / texels_per_m − L/2`` and likewise y.
    Resampled from one master texture with area averaging, so it does not alias when small.
    """
    master = _master_tissue(material)
    height = max(8, round(TISSUE_WIDTH_M * texels_per_m))
    width = max(8, round(TISSUE_LENGTH_M * texels_per_m))
    if (height, width) == master.shape[:2]:
        return master
    interp = cv2.INTER_AREA if width < master.shape[1] else cv2.INTER_LINEAR
    out = cv2.resize(master, (width, height), interpolation=interp).astype(np.float32)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=8)
def drape(height: int, width: int) -> F32:
    """A dark blue surgical drape filling an image: soft folds and a fine weave, BGR albedo."""
    rng = _rng("drape", str(height), str(width))
    scale = max(width / 960.0, 1e-3)
    folds = smooth_noise(rng, height // 3 + 2, width, 90 * scale, octaves=3)
    folds = np.asarray(
        cv2.resize(folds, (width, height), interpolation=cv2.INTER_CUBIC), np.float32
    )
    weave = smooth_noise(rng, height, width, 1.5, octaves=1)
    lum = 0.85 + 0.22 * folds + 0.04 * weave
    base = np.array((0.20, 0.14, 0.11), np.float32)
    out = np.asarray(np.clip(base[None, None, :] * lum[..., None], 0.0, 1.0), np.float32)
    out.setflags(write=False)
    return out


def platform_texture(height: int, width: int, texels_per_m: float) -> F32:
    """The 3D-printed grey platform's top: faint diagonal layer lines and speckle, BGR albedo."""
    rng = _rng("platform", str(height), str(width))
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    period = max(2.0, 0.0008 * texels_per_m)  # 0.8 mm extrusion width, at least 2 texels
    lines = np.sin((rows + cols) * (2 * np.pi / (period * 1.414))).astype(np.float32)
    lum = 1.0 + 0.035 * lines + 0.03 * smooth_noise(rng, height, width, 6.0, octaves=2)
    base = np.array((0.52, 0.52, 0.50), np.float32)
    out: F32 = np.clip(base[None, None, :] * lum[..., None], 0.0, 1.0).astype(np.float32)
    return out
