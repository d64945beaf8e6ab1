"""The simulated teleoperator: a random sequence of palpations, pulls and rests.

The operator drives the *actual* tool-tip position (stage frame) with minimum-jerk moves, plus
hand tremor. Actions, as the study's operator did them:

- **palpate**: move above a random tissue point (mean speed 1-2.5 cm/s, so minimum-jerk peaks
  stay under about 5 cm/s), press to the indentation that gives a target normal force of 1-8 N
  with the material's instantaneous stiffness, over 0.5-1.5 s; hold 0.2-1 s (the force
  relaxes); release.
- **pull**: open the jaw above a point, descend 1-2.5 mm into the surface, close the jaw (the
  grasp starts when it is shut), drag in a random in-plane direction at 0.8-2 cm/s, 5-20 mm
  chosen for a lateral force of 0.5-3 N on this material,
  hold 0.2-0.6 s, open the jaw (the grasp ends), lift.
- **rest**: rise a little and hold still 0.5-2 s.

A clip opens with a palpation and a pull (when they fit), then draws actions at random.

Tremor: three sinusoids per axis at 8-12 Hz, about 0.05-0.1 mm RMS per axis (0.1-0.3 mm peak),
faded in and out over the first and last 0.3 s, so the clip starts and ends exactly at the same
rest pose above the tissue (a fake can loop it). The wrist (roll, pitch, yaw) moves to new
random angles during each approach; the jaw opens and closes per action. Everything is
sampled at the physics rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from acquisition.sim.rig import TISSUE_SIZE_M

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Rest pose height above the tissue surface, m.
REST_HEIGHT_M = 0.03
#: Half-extents (m) of the region where the operator starts a touch: clear of the clamps that
#: cover the sheet's short ends and of its long edges. Drags may end up to 6 mm further out.
TOUCH_HALF_EXTENT_M = (TISSUE_SIZE_M[0] / 2 - 0.0225, TISSUE_SIZE_M[1] / 2 - 0.011)
_DRAG_MARGIN_M = 0.006
#: Every clip opens with a palpation then a pull (where the clip is long enough), as the
#: study's protocol had both in each session: a short clip of random actions alone often has
#: no pull (a third of 14 s clips), and a split then holds too few lateral forces to learn
#: them. After the opening, actions are drawn with these odds (palpate, pull, rest).
OPENING_ACTIONS = ("palpate", "pull")
ACTION_ODDS = (0.4, 0.4, 0.2)
_TREMOR_FADE_S = 0.3
_FINAL_REST_S = 0.4


@dataclass(frozen=True)
class OperatorPlan:
    """The operator's motion on the physics grid ``t_s`` (n,)."""

    t_s: F64
    tip_stage_m: F64
    """(n, 3) actual tool-tip position, stage frame (tremor included)."""
    wrist_rad: F64
    """(n, 3) roll, wrist pitch, wrist yaw."""
    jaw_rad: F64
    """(n,) actual jaw angle (it stops on the tissue when grasping)."""
    jaw_setpoint_rad: F64
    """(n,) commanded jaw angle (below the actual one while squeezing the tissue)."""
    grasped: BoolArray
    """(n,) whether the jaws hold the tissue."""
    actions: tuple[tuple[str, float, float], ...]
    """(kind, start s, end s) per action, for tests and plots."""


@dataclass
class _Track:
    """Piecewise minimum-jerk keyframes of one signal (position, wrist or jaw)."""

    value: F64
    pieces: list[tuple[float, float, F64, F64]] = field(default_factory=list)

    def move(self, t0: float, t1: float, target: F64) -> None:
        self.pieces.append((t0, t1, self.value.copy(), np.asarray(target, dtype=np.float64)))
        self.value = np.asarray(target, dtype=np.float64).copy()

    def sample(self, t: F64) -> F64:
        """The signal at sorted times ``t``: each piece eases in, then holds its target."""
        out = np.empty((t.shape[0], self.value.shape[0]))
        out[:] = self.pieces[0][2] if self.pieces else self.value
        for t0, t1, v0, v1 in self.pieces:
            i0, i1 = np.searchsorted(t, [t0, t1])
            out[i1:] = v1
            tau = (t[i0:i1] - t0) / max(t1 - t0, 1e-9)
            s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
            out[i0:i1] = v0 + (v1 - v0) * s[:, None]
        return out


def _min_jerk_duration(distance_m: float, mean_speed_mps: float, floor_s: float) -> float:
    return max(distance_m / mean_speed_mps, floor_s)


@dataclass
class _Arm:
    """The operator's keyframed signals and rest pose while one clip's actions are planned."""

    rest: F64
    """Rest tool-tip position, stage frame (m)."""
    roll0: float
    """The clip's base roll (rad); each approach draws a new roll around it."""
    jaw_rest: float = 0.25
    pos: _Track = field(init=False)
    wrist: _Track = field(init=False)
    jaw: _Track = field(init=False)
    jaw_sp: _Track = field(init=False)
    grasp_spans: list[tuple[float, float]] = field(default_factory=list)
    """(start s, end s) of each grasp."""

    def __post_init__(self) -> None:
        self.pos = _Track(self.rest.copy())
        self.wrist = _Track(self.wrist_rest.copy())
        self.jaw = _Track(np.array([self.jaw_rest]))
        self.jaw_sp = _Track(np.array([self.jaw_rest]))

    @property
    def wrist_rest(self) -> F64:
        """Rest wrist angles (roll, pitch, yaw; rad)."""
        return np.array([self.roll0, 0.0, 0.0])

    def home_time(self, p: F64) -> float:
        """Seconds to return from ``p`` to rest and settle there."""
        return _min_jerk_duration(float(np.linalg.norm(p - self.rest)), 0.02, 0.4) + _FINAL_REST_S

    def move_jaw(self, t0: float, t1: float, angle_rad: float) -> None:
        """Move the jaw and its setpoint together (no tissue between the jaws)."""
        self.jaw.move(t0, t1, np.array([angle_rad]))
        self.jaw_sp.move(t0, t1, np.array([angle_rad]))


@dataclass(frozen=True)
class _Approach:
    """The move above the next touch point that palpations and pulls start with."""

    target_xy: F64
    """Touch point on the tissue surface, stage frame (m)."""
    hover: float
    """Height above the surface of the approach point (m)."""
    approach: F64
    """The point above ``target_xy`` at ``hover`` (m)."""
    t_move: float
    """Duration of the approach move (s)."""
    wrist: F64
    """Wrist angles reached during the approach (rad)."""


def _draw_approach(rng: np.random.Generator, arm: _Arm) -> _Approach:
    """Draw the next touch point, the approach above it and the wrist angles to reach."""
    hx, hy = TOUCH_HALF_EXTENT_M
    target_xy = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy)])
    hover = float(rng.uniform(0.004, 0.008))
    approach = np.array([target_xy[0], target_xy[1], hover])
    t_move = _min_jerk_duration(
        float(np.linalg.norm(approach - arm.pos.value)), float(rng.uniform(0.01, 0.025)), 0.3
    )
    roll0 = arm.roll0
    new_wrist = np.array(
        [roll0 + rng.uniform(-0.3, 0.3), rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25)]
    )
    return _Approach(target_xy, hover, approach, t_move, new_wrist)


def _plan_palpate(
    rng: np.random.Generator,
    arm: _Arm,
    a: _Approach,
    t: float,
    clip_seconds: float,
    instantaneous_stiffness: float,
) -> float | None:
    """Keyframe one palpation from ``t``; its end time, or None (nothing moved) if it does not
    fit in the clip with the way home."""
    force = float(rng.uniform(1.0, 8.0))
    depth = (force / instantaneous_stiffness) ** (2.0 / 3.0)
    t_press = float(rng.uniform(0.5, 1.5))
    t_hold = float(rng.uniform(0.2, 1.0))
    t_release = float(rng.uniform(0.3, 0.8))
    duration = a.t_move + t_press + t_hold + t_release
    if t + duration + arm.home_time(a.approach) > clip_seconds:
        return None
    arm.pos.move(t, t + a.t_move, a.approach)
    arm.wrist.move(t, t + a.t_move, a.wrist)
    arm.move_jaw(t, t + a.t_move, float(rng.uniform(0.0, 0.1)))
    t += a.t_move
    arm.pos.move(t, t + t_press, np.array([a.target_xy[0], a.target_xy[1], -depth]))
    t += t_press + t_hold
    arm.pos.move(t, t + t_release, a.approach)
    t += t_release
    return t


def _drag_end_xy(rng: np.random.Generator, target_xy: F64, grasp_stiffness_n_per_m: float) -> F64:
    """Where a drag from ``target_xy`` ends (m, stage frame): a random direction, its length
    set by a target lateral force, kept within reach of the touch region."""
    hx, hy = TOUCH_HALF_EXTENT_M
    angle = float(rng.uniform(0.0, 2.0 * np.pi))
    lateral_n = float(rng.uniform(0.5, 3.0))
    distance = float(np.clip(lateral_n / grasp_stiffness_n_per_m, 0.005, 0.02))
    end_xy = target_xy + distance * np.array([np.cos(angle), np.sin(angle)])
    reach = np.array([hx, hy]) + _DRAG_MARGIN_M
    clipped: F64 = np.clip(end_xy, -reach, reach)
    return clipped


def _plan_pull(
    rng: np.random.Generator,
    arm: _Arm,
    a: _Approach,
    t: float,
    clip_seconds: float,
    grasp_stiffness_n_per_m: float,
) -> float | None:
    """Keyframe one grasp-and-drag from ``t``; its end time, or None (nothing moved) if it
    does not fit in the clip with the way home."""
    grasp_depth = float(rng.uniform(0.001, 0.0025))
    t_down = float(rng.uniform(0.3, 0.6))
    t_close = float(rng.uniform(0.25, 0.4))
    end_xy = _drag_end_xy(rng, a.target_xy, grasp_stiffness_n_per_m)
    drag = float(np.linalg.norm(end_xy - a.target_xy))
    t_drag = _min_jerk_duration(drag, float(rng.uniform(0.008, 0.02)), 0.5)
    t_hold = float(rng.uniform(0.2, 0.6))
    t_open = float(rng.uniform(0.25, 0.4))
    t_lift = float(rng.uniform(0.3, 0.6))
    end_hover = np.array([end_xy[0], end_xy[1], a.hover])
    duration = a.t_move + t_down + t_close + t_drag + t_hold + t_open + t_lift
    if t + duration + arm.home_time(end_hover) > clip_seconds:
        return None
    opened = float(rng.uniform(0.5, 0.8))
    arm.pos.move(t, t + a.t_move, a.approach)
    arm.wrist.move(t, t + a.t_move, a.wrist)
    arm.move_jaw(t, t + a.t_move, opened)
    t += a.t_move
    arm.pos.move(t, t + t_down, np.array([a.target_xy[0], a.target_xy[1], -grasp_depth]))
    t += t_down
    # The jaw stops on the tissue; its setpoint goes further (the squeeze).
    arm.jaw.move(t, t + t_close, np.array([float(rng.uniform(0.02, 0.06))]))
    arm.jaw_sp.move(t, t + t_close, np.array([float(rng.uniform(-0.2, -0.1))]))
    t += t_close
    grasp_from = t
    arm.pos.move(t, t + t_drag, np.array([end_xy[0], end_xy[1], -grasp_depth]))
    t += t_drag + t_hold
    arm.grasp_spans.append((grasp_from, t))
    arm.move_jaw(t, t + t_open, opened)
    t += t_open
    arm.pos.move(t, t + t_lift, end_hover)
    t += t_lift
    return t


def _plan_rest(rng: np.random.Generator, arm: _Arm, t: float, clip_seconds: float) -> float | None:
    """Keyframe one rise-and-hold from ``t``; its end time, or None (nothing moved) if it does
    not fit in the clip with the way home."""
    height = float(rng.uniform(0.01, 0.03))
    up = np.array([arm.pos.value[0], arm.pos.value[1], height])
    t_up = _min_jerk_duration(float(np.linalg.norm(up - arm.pos.value)), 0.02, 0.3)
    t_rest = float(rng.uniform(0.5, 2.0))
    if t + t_up + t_rest + arm.home_time(up) > clip_seconds:
        return None
    arm.pos.move(t, t + t_up, up)
    arm.move_jaw(t, t + t_up, arm.jaw_rest)
    t += t_up + t_rest
    return t


def _plan_home(arm: _Arm, t: float, clip_seconds: float) -> None:
    """Keyframe the return to the rest pose from ``t``, cut short to end inside the clip."""
    t_home = _min_jerk_duration(float(np.linalg.norm(arm.rest - arm.pos.value)), 0.02, 0.4)
    t_home = min(t_home, max(clip_seconds - t - 0.05, 0.05))
    arm.pos.move(t, t + t_home, arm.rest)
    arm.wrist.move(t, t + t_home, arm.wrist_rest)
    arm.move_jaw(t, t + t_home, arm.jaw_rest)


def plan_operator(
    rng: np.random.Generator,
    clip_seconds: float,
    rate_hz: float,
    instantaneous_stiffness: float,
    grasp_stiffness_n_per_m: float,
) -> OperatorPlan:
    """Draw one clip's action sequence and sample it at ``rate_hz`` over ``[0, clip_seconds]``.

    ``instantaneous_stiffness`` (N/m^1.5) converts target press forces to indentations;
    ``grasp_stiffness_n_per_m`` (N/m) sets each drag's length (5-20 mm) from a target lateral
    force of 0.5-3 N, so pulls stay in the study's lateral-force range on both materials.
    """
    rest = np.array([rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), REST_HEIGHT_M])
    arm = _Arm(rest=rest, roll0=rng.uniform(-0.4, 0.4))
    actions: list[tuple[str, float, float]] = []
    t = float(rng.uniform(0.3, 0.6))
    # A short clip still gets its opening actions if they fit: each is redrawn a few times
    # before giving up (a later action that does not fit ends the sequence).
    retries = 30
    while True:
        first = len(actions) < len(OPENING_ACTIONS)
        kind = (
            OPENING_ACTIONS[len(actions)]
            if first
            else str(rng.choice(["palpate", "pull", "rest"], p=list(ACTION_ODDS)))
        )
        a = _draw_approach(rng, arm)
        if kind == "palpate":
            end = _plan_palpate(rng, arm, a, t, clip_seconds, instantaneous_stiffness)
        elif kind == "pull":
            end = _plan_pull(rng, arm, a, t, clip_seconds, grasp_stiffness_n_per_m)
        else:
            end = _plan_rest(rng, arm, t, clip_seconds)
        if end is None:
            if first and retries > 0:
                retries -= 1
                continue
            break
        actions.append((kind, t, end))
        # A short pause between actions, as a teleoperator's hand settles.
        t = end + float(rng.uniform(0.05, 0.3))
    _plan_home(arm, t, clip_seconds)
    return _sample_plan(rng, arm, clip_seconds, rate_hz, tuple(actions))


def _sample_plan(
    rng: np.random.Generator,
    arm: _Arm,
    clip_seconds: float,
    rate_hz: float,
    actions: tuple[tuple[str, float, float], ...],
) -> OperatorPlan:
    """Sample the keyframed signals on the physics grid and add hand tremor to the tip."""
    n = round(clip_seconds * rate_hz) + 1
    grid = np.arange(n) / rate_hz
    tip = arm.pos.sample(grid) + _tremor(rng, grid, clip_seconds)
    grasped = np.zeros(n, dtype=bool)
    for g0, g1 in arm.grasp_spans:
        grasped |= (grid >= g0) & (grid < g1)
    return OperatorPlan(
        t_s=grid,
        tip_stage_m=tip,
        wrist_rad=arm.wrist.sample(grid),
        jaw_rad=arm.jaw.sample(grid)[:, 0],
        jaw_setpoint_rad=arm.jaw_sp.sample(grid)[:, 0],
        grasped=grasped,
        actions=actions,
    )


def _tremor(rng: np.random.Generator, t: F64, clip_seconds: float) -> F64:
    """Physiological hand tremor (m), (n, 3): 8-12 Hz, slowly modulated, faded at both ends."""
    out = np.zeros((t.shape[0], 3))
    for axis in range(3):
        for _ in range(3):
            freq = rng.uniform(8.0, 12.0)
            amp = rng.uniform(0.03e-3, 0.07e-3)
            phase = rng.uniform(0.0, 2.0 * np.pi)
            mod_f = rng.uniform(0.1, 0.5)
            mod_p = rng.uniform(0.0, 2.0 * np.pi)
            envelope = 0.75 + 0.25 * np.sin(2.0 * np.pi * mod_f * t + mod_p)
            out[:, axis] += amp * envelope * np.sin(2.0 * np.pi * freq * t + phase)
    fade = np.clip(np.minimum(t, clip_seconds - t) / _TREMOR_FADE_S, 0.0, 1.0)
    fade = fade**2 * (3.0 - 2.0 * fade)
    return out * fade[:, None]
