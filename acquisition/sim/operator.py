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
    hx, hy = TOUCH_HALF_EXTENT_M
    rest = np.array([rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), REST_HEIGHT_M])
    roll0 = rng.uniform(-0.4, 0.4)
    wrist_rest = np.array([roll0, 0.0, 0.0])
    jaw_rest = 0.25
    pos = _Track(rest.copy())
    wrist = _Track(wrist_rest.copy())
    jaw = _Track(np.array([jaw_rest]))
    jaw_sp = _Track(np.array([jaw_rest]))
    grasp_spans: list[tuple[float, float]] = []
    actions: list[tuple[str, float, float]] = []

    def home_time(p: F64) -> float:
        return _min_jerk_duration(float(np.linalg.norm(p - rest)), 0.02, 0.4) + _FINAL_REST_S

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
        target_xy = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy)])
        hover = float(rng.uniform(0.004, 0.008))
        approach = np.array([target_xy[0], target_xy[1], hover])
        t_move = _min_jerk_duration(
            float(np.linalg.norm(approach - pos.value)), float(rng.uniform(0.01, 0.025)), 0.3
        )
        new_wrist = np.array(
            [roll0 + rng.uniform(-0.3, 0.3), rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25)]
        )
        if kind == "palpate":
            force = float(rng.uniform(1.0, 8.0))
            depth = (force / instantaneous_stiffness) ** (2.0 / 3.0)
            t_press = float(rng.uniform(0.5, 1.5))
            t_hold = float(rng.uniform(0.2, 1.0))
            t_release = float(rng.uniform(0.3, 0.8))
            duration = t_move + t_press + t_hold + t_release
            if t + duration + home_time(approach) > clip_seconds:
                if first and retries > 0:
                    retries -= 1
                    continue
                break
            start = t
            pos.move(t, t + t_move, approach)
            wrist.move(t, t + t_move, new_wrist)
            closed = float(rng.uniform(0.0, 0.1))
            jaw.move(t, t + t_move, np.array([closed]))
            jaw_sp.move(t, t + t_move, np.array([closed]))
            t += t_move
            pos.move(t, t + t_press, np.array([target_xy[0], target_xy[1], -depth]))
            t += t_press + t_hold
            pos.move(t, t + t_release, approach)
            t += t_release
        elif kind == "pull":
            grasp_depth = float(rng.uniform(0.001, 0.0025))
            t_down = float(rng.uniform(0.3, 0.6))
            t_close = float(rng.uniform(0.25, 0.4))
            angle = float(rng.uniform(0.0, 2.0 * np.pi))
            lateral_n = float(rng.uniform(0.5, 3.0))
            distance = float(np.clip(lateral_n / grasp_stiffness_n_per_m, 0.005, 0.02))
            end_xy = target_xy + distance * np.array([np.cos(angle), np.sin(angle)])
            reach = np.array([hx, hy]) + _DRAG_MARGIN_M
            end_xy = np.clip(end_xy, -reach, reach)
            drag = float(np.linalg.norm(end_xy - target_xy))
            t_drag = _min_jerk_duration(drag, float(rng.uniform(0.008, 0.02)), 0.5)
            t_hold = float(rng.uniform(0.2, 0.6))
            t_open = float(rng.uniform(0.25, 0.4))
            t_lift = float(rng.uniform(0.3, 0.6))
            end_hover = np.array([end_xy[0], end_xy[1], hover])
            duration = t_move + t_down + t_close + t_drag + t_hold + t_open + t_lift
            if t + duration + home_time(end_hover) > clip_seconds:
                if first and retries > 0:
                    retries -= 1
                    continue
                break
            start = t
            opened = float(rng.uniform(0.5, 0.8))
            pos.move(t, t + t_move, approach)
            wrist.move(t, t + t_move, new_wrist)
            jaw.move(t, t + t_move, np.array([opened]))
            jaw_sp.move(t, t + t_move, np.array([opened]))
            t += t_move
            pos.move(t, t + t_down, np.array([target_xy[0], target_xy[1], -grasp_depth]))
            t += t_down
            # The jaw stops on the tissue; its setpoint goes further (the squeeze).
            jaw.move(t, t + t_close, np.array([float(rng.uniform(0.02, 0.06))]))
            jaw_sp.move(t, t + t_close, np.array([float(rng.uniform(-0.2, -0.1))]))
            t += t_close
            grasp_from = t
            pos.move(t, t + t_drag, np.array([end_xy[0], end_xy[1], -grasp_depth]))
            t += t_drag + t_hold
            grasp_spans.append((grasp_from, t))
            jaw.move(t, t + t_open, np.array([opened]))
            jaw_sp.move(t, t + t_open, np.array([opened]))
            t += t_open
            pos.move(t, t + t_lift, end_hover)
            t += t_lift
        else:
            height = float(rng.uniform(0.01, 0.03))
            up = np.array([pos.value[0], pos.value[1], height])
            t_up = _min_jerk_duration(float(np.linalg.norm(up - pos.value)), 0.02, 0.3)
            t_rest = float(rng.uniform(0.5, 2.0))
            if t + t_up + t_rest + home_time(up) > clip_seconds:
                if first and retries > 0:
                    retries -= 1
                    continue
                break
            start = t
            pos.move(t, t + t_up, up)
            jaw.move(t, t + t_up, np.array([jaw_rest]))
            jaw_sp.move(t, t + t_up, np.array([jaw_rest]))
            t += t_up + t_rest
        actions.append((kind, start, t))
        # A short pause between actions, as a teleoperator's hand settles.
        t += float(rng.uniform(0.05, 0.3))

    t_home = _min_jerk_duration(float(np.linalg.norm(rest - pos.value)), 0.02, 0.4)
    t_home = min(t_home, max(clip_seconds - t - 0.05, 0.05))
    pos.move(t, t + t_home, rest)
    wrist.move(t, t + t_home, wrist_rest)
    jaw.move(t, t + t_home, np.array([jaw_rest]))
    jaw_sp.move(t, t + t_home, np.array([jaw_rest]))

    n = round(clip_seconds * rate_hz) + 1
    grid = np.arange(n) / rate_hz
    tip = pos.sample(grid) + _tremor(rng, grid, clip_seconds)
    grasped = np.zeros(n, dtype=bool)
    for g0, g1 in grasp_spans:
        grasped |= (grid >= g0) & (grid < g1)
    return OperatorPlan(
        t_s=grid,
        tip_stage_m=tip,
        wrist_rad=wrist.sample(grid),
        jaw_rad=jaw.sample(grid)[:, 0],
        jaw_setpoint_rad=jaw_sp.sample(grid)[:, 0],
        grasped=grasped,
        actions=tuple(actions),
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
