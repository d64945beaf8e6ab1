"""The tissue's contact model: normal Hunt-Crossley force with relaxation, tangential forces.

Normal (indentation δ ≥ 0 in m, below the undeformed top surface at stage z = 0):

    F_n = k·δ^1.5 + b·δ^1.5·δ̇ + F_m,      dF_m/dt = k_m·d(δ^1.5)/dt − F_m/τ_r

The Maxwell branch ``F_m`` (stiffness ``k_m``, relaxation time ``τ_r``) makes a held press
relax from ``(k + k_m)·δ^1.5`` towards ``k·δ^1.5``, as silicone does; it is integrated exactly
for piecewise-linear input with a first-order recursive filter. The tissue pushes only
(``F_n ≥ 0``): on a fast release the surface separates from the tip.

Tangential (stage x, y): while the jaws hold the tissue, a spring ``k_t`` pulls the grasped
point back to its anchor (the force the tool applies points along the drag). Otherwise the
contact sticks with a pre-sliding stiffness ``k_f`` until the force reaches the Coulomb limit
``μ·F_n``, then slides (an elasto-plastic friction model that needs no velocity threshold).

Forces here are those the *tool applies to the tissue*; the stage-frame vector is
``(F_tx, F_ty, −F_n)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from schemas.conditions import Material

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Equilibrium Hunt-Crossley stiffness of M1, N/m^1.5 (8 N at about 8 mm).
M1_STIFFNESS = 1.1e4
#: M2 (DragonSkin 10) is this much stiffer than M1.
M2_STIFFNESS_RATIO = 2.5


@dataclass(frozen=True)
class TissueParameters:
    """One clip's tissue (SI units)."""

    material: Material
    stiffness: float
    """k, N/m^1.5 (equilibrium branch)."""
    maxwell_stiffness: float
    """k_m, N/m^1.5."""
    relaxation_time_s: float
    damping_per_mps: float
    """Hunt-Crossley α: b = α·k, in s/m."""
    grasp_stiffness_n_per_m: float
    """k_t: spring of the grasped point, N/m."""
    friction_coefficient: float
    presliding_stiffness_n_per_m: float

    @property
    def instantaneous_stiffness(self) -> float:
        """k + k_m: the stiffness of a press much faster than the relaxation time."""
        return self.stiffness + self.maxwell_stiffness

    def as_parameters(self) -> dict[str, float | str]:
        """For ``SimulationTruth.parameters``."""
        return {
            "tissue_material": str(self.material),
            "tissue_stiffness_n_per_m1_5": self.stiffness,
            "tissue_maxwell_stiffness_n_per_m1_5": self.maxwell_stiffness,
            "tissue_relaxation_time_s": self.relaxation_time_s,
            "tissue_damping_s_per_m": self.damping_per_mps,
            "tissue_grasp_stiffness_n_per_m": self.grasp_stiffness_n_per_m,
            "tissue_friction_coefficient": self.friction_coefficient,
            "tissue_presliding_stiffness_n_per_m": self.presliding_stiffness_n_per_m,
        }


def draw_tissue(rng: np.random.Generator, material: Material) -> TissueParameters:
    """One clip's tissue: nominal values per material, each varied by about ±10 %."""
    ratio = M2_STIFFNESS_RATIO if material is Material.M2 else 1.0
    k = M1_STIFFNESS * ratio * rng.uniform(0.9, 1.1)
    return TissueParameters(
        material=material,
        stiffness=k,
        maxwell_stiffness=k * rng.uniform(0.2, 0.35),
        relaxation_time_s=float(rng.uniform(1.0, 3.0)),
        damping_per_mps=float(rng.uniform(0.2, 0.5)),
        grasp_stiffness_n_per_m=(150.0 if material is Material.M1 else 330.0)
        * rng.uniform(0.9, 1.1),
        friction_coefficient=float(rng.uniform(0.5, 0.9)),
        presliding_stiffness_n_per_m=(500.0 if material is Material.M1 else 1000.0)
        * rng.uniform(0.9, 1.1),
    )


@dataclass(frozen=True)
class ContactState:
    """The contact on the physics grid (n samples)."""

    indentation_m: F64
    normal_force_n: F64
    tangential_force_n: F64
    """(n, 2) stage x, y."""
    grasped: BoolArray
    grasp_anchor_m: F64
    """(n, 2) stage x, y of the grasped point when the jaws closed (tip position when not)."""

    @property
    def force_stage_n(self) -> F64:
        """(n, 3) the force the tool applies to the tissue, stage axes."""
        return np.column_stack([self.tangential_force_n, -self.normal_force_n])


def first_order_filter(x: F64, gain: float, decay: float) -> F64:
    """y[i] = gain·x[i] + decay·y[i-1], y[-1] = 0: what ``scipy.signal.lfilter([gain],
    [1, -decay], x)`` computes, with the same floating-point operations (so the same bits),
    without importing ``scipy.signal`` (seconds of start-up). A plain loop: tens of ms for a
    minute at 1 kHz."""
    out: list[float] = []
    append = out.append
    y = 0.0
    for v in (gain * np.asarray(x, np.float64)).tolist():
        y = v + decay * y
        append(y)
    return np.asarray(out, np.float64)


def normal_force(params: TissueParameters, indentation_m: F64, rate_hz: float) -> F64:
    """Hunt-Crossley force with the Maxwell relaxation branch, (n,) N, on a uniform grid."""
    delta = np.maximum(np.asarray(indentation_m, dtype=np.float64), 0.0)
    u = delta**1.5
    rate = np.gradient(delta) * rate_hz
    decay = float(np.exp(-1.0 / (rate_hz * params.relaxation_time_s)))
    km = params.maxwell_stiffness
    # F_m[i] = decay·F_m[i-1] + k_m·(u[i] − u[i-1]), relaxed before the first sample.
    steps = np.diff(u, prepend=u[:1])
    maxwell = first_order_filter(steps, km, decay)
    force = params.stiffness * u * (1.0 + params.damping_per_mps * rate) + maxwell
    return np.where(delta > 0.0, np.maximum(force, 0.0), 0.0)


def contact(
    params: TissueParameters,
    tip_stage_m: F64,
    grasped: BoolArray,
    rate_hz: float,
) -> ContactState:
    """The contact forces for a tip trajectory (n, 3, stage frame) and grasp flags (n,)."""
    tip = np.asarray(tip_stage_m, dtype=np.float64)
    delta = np.maximum(-tip[:, 2], 0.0)
    held = np.asarray(grasped, dtype=bool) & (delta > 0.0)
    fn = normal_force(params, delta, rate_hz)
    ft, anchor = _tangential(params, tip[:, :2], delta, fn, held)
    return ContactState(
        indentation_m=delta,
        normal_force_n=fn,
        tangential_force_n=ft,
        grasped=held,
        grasp_anchor_m=anchor,
    )


def _tangential(
    params: TissueParameters,
    xy: F64,
    delta: F64,
    fn: F64,
    held: BoolArray,
) -> tuple[F64, F64]:
    """Grasp spring and stick-slip friction, stepped sample by sample over contact samples."""
    n = xy.shape[0]
    force = np.zeros((n, 2))
    anchor = xy.copy()
    in_contact = np.flatnonzero(delta > 0.0)
    if in_contact.size == 0:
        return force, anchor
    kt = params.grasp_stiffness_n_per_m
    kf = params.presliding_stiffness_n_per_m
    mu = params.friction_coefficient
    xs = xy[:, 0].tolist()
    ys = xy[:, 1].tolist()
    fns = fn.tolist()
    helds = held.tolist()
    fx = [0.0] * n
    fy = [0.0] * n
    ax = list(xs)
    ay = list(ys)
    stick_x = stick_y = 0.0
    previous = -2
    was_held = False
    for i in in_contact.tolist():
        x, y = xs[i], ys[i]
        if i != previous + 1:
            # A new touch: the contact point sticks where the tip met the surface.
            stick_x, stick_y = x, y
            was_held = False
        previous = i
        if helds[i]:
            if not was_held:
                stick_x, stick_y = x, y
            was_held = True
            gx, gy = kt * (x - stick_x), kt * (y - stick_y)
            ax[i], ay[i] = stick_x, stick_y
        else:
            if was_held:
                # The jaws opened: the tissue slips back under the tip.
                stick_x, stick_y = x, y
                was_held = False
            gx, gy = kf * (x - stick_x), kf * (y - stick_y)
            limit = mu * fns[i]
            size = (gx * gx + gy * gy) ** 0.5
            if size > limit:
                scale = limit / size
                gx, gy = gx * scale, gy * scale
                stick_x, stick_y = x - gx / kf, y - gy / kf
        fx[i], fy[i] = gx, gy
    force[:, 0] = fx
    force[:, 1] = fy
    anchor[:, 0] = ax
    anchor[:, 1] = ay
    return force, anchor
