"""The trajectory the servo follows, timed by TOPP-RA and checked where it is executed.

The servo of the MuJoCo twin does not step from waypoint to waypoint: it follows
:func:`hermite_reference`, a C1 cubic Hermite through the timed samples of a plan.
So the limits are enforced on that curve:

1. the planned (densified) joint path becomes a cubic spline ``q(s)`` and TOPP-RA
   (``toppra``, Pham & Pham 2018) finds the time-optimal ``s(t)`` under the joint
   velocity and acceleration limits and the motor torques of MuJoCo's inverse
   dynamics *with the held board* (:class:`~apprentice.planning.dynamics.Dynamics`);
   a payload no speed makes feasible (the static torque alone exceeds a motor's)
   is refused here, at planning time (``PlanningError("payload")``);
2. the TOPP-RA trajectory is sampled every :data:`SAMPLE` seconds: those samples
   and times are the plan;
3. the Hermite through the samples is checked exactly where its extremes lie
   (acceleration is linear on each piece, velocity quadratic) and its torques at
   every sample from both sides; where it overshoots, time is stretched uniformly:
   velocity scales with ``1/k``, acceleration with ``1/k^2``, and the torque's
   dynamic part ``tau(q, v, a) - tau(q, 0, 0)`` with ``1/k^2`` too, so the stretch
   ``k`` that brings every ratio to at most 1 is computed, not searched for.

:func:`limit_ratios` measures any timed trajectory the same way (tests and the
planning benchmark sample the executed reference densely with it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from apprentice.errors import PlanningError

#: Time (s) between the samples of a timed plan.
SAMPLE = 0.04
#: TOPP-RA grid points per path (at most), and per joint-space radian (at least).
GRID_MAX = 120
GRID_PER_RAD = 12.0

Torques = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def hermite_reference(
    path: np.ndarray, times: np.ndarray, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Servo reference on ``grid``: a C1 cubic Hermite through the timed waypoints.

    Waypoint velocities are finite differences (zero at both ends), so position,
    velocity and acceleration feed-forward agree with each other.
    """
    if len(path) < 2 or len(grid) == 0 or float(times[-1]) <= 0.0:
        rest = np.repeat(path[-1:], len(grid), axis=0)
        return rest, np.zeros_like(rest), np.zeros_like(rest)
    slopes = _slopes(path, times)
    t = np.clip(grid, times[0], times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    h = (times[k + 1] - times[k])[:, None]
    u = ((t - times[k])[:, None]) / h
    p0, p1, m0, m1 = path[k], path[k + 1], slopes[k] * h, slopes[k + 1] * h
    u2, u3 = u * u, u * u * u
    pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1
    pos += (u3 - u2) * m1
    vel = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * p1) / h
    vel += (3 * u2 - 2 * u) * m1 / h
    acc = ((12 * u - 6) * p0 + (6 * u - 4) * m0 + (-12 * u + 6) * p1 + (6 * u - 2) * m1) / (h * h)
    return pos, vel, acc


def _slopes(path: np.ndarray, times: np.ndarray) -> np.ndarray:
    slopes = np.gradient(path, times, axis=0) if len(path) > 2 else np.zeros_like(path)
    slopes[0] = slopes[-1] = 0.0
    return np.asarray(slopes)


@dataclass(frozen=True, slots=True)
class Extremes:
    """Where the Hermite's limits are decided: per piece and joint, and per sample."""

    #: largest |velocity| on each piece (N-1 x dof)
    velocity: np.ndarray
    #: |acceleration| at both ends of each piece (2 x N-1 x dof)
    acceleration: np.ndarray
    #: the acceleration at every sample from the piece before and after it (2 x N x dof)
    sample_acc: np.ndarray
    slopes: np.ndarray


def extremes(path: np.ndarray, times: np.ndarray) -> Extremes:
    """The exact maxima of the Hermite's velocity and acceleration, piece by piece."""
    n, dof = path.shape
    slopes = _slopes(path, times)
    if n < 2:
        zero = np.zeros((0, dof))
        return Extremes(zero, np.zeros((2, 0, dof)), np.zeros((2, n, dof)), slopes)
    h = np.diff(times)[:, None]
    p0, p1 = path[:-1], path[1:]
    m0, m1 = slopes[:-1] * h, slopes[1:] * h
    # acceleration * h^2 at u = 0 and u = 1
    a0 = (-6 * p0 - 4 * m0 + 6 * p1 - 2 * m1) / (h * h)
    a1 = (6 * p0 + 2 * m0 - 6 * p1 + 4 * m1) / (h * h)
    # velocity * h = A u^2 + B u + C: ends and the vertex
    qa = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1
    qb = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
    vmax = np.maximum(np.abs(m0), np.abs(m1))
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.where(np.abs(qa) > 1e-12, -qb / (2 * qa), -1.0)
    inside = (uv > 0.0) & (uv < 1.0)
    vertex = np.where(inside, np.abs(qa * uv * uv + qb * uv + m0), 0.0)
    velocity = np.maximum(vmax, vertex) / h
    sample_acc = np.zeros((2, n, dof))
    sample_acc[0, 1:] = a1  # arriving
    sample_acc[1, :-1] = a0  # leaving
    sample_acc[0, 0] = a0[0]
    sample_acc[1, -1] = a1[-1]
    return Extremes(velocity, np.stack((np.abs(a0), np.abs(a1))), sample_acc, slopes)


def limit_ratios(
    path: np.ndarray,
    times: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    torques: Torques | None = None,
    torque: np.ndarray | None = None,
) -> dict[str, float]:
    """Largest |v|/v_max, |a|/a_max (and |tau|/tau_max) of the executed Hermite."""
    ext = extremes(path, times)
    out = {
        "velocity": float(np.max(ext.velocity / velocity)) if len(ext.velocity) else 0.0,
        "acceleration": float(np.max(ext.acceleration / acceleration))
        if ext.acceleration.size
        else 0.0,
    }
    if torques is not None and torque is not None:
        tau = np.stack([torques(path, ext.slopes, ext.sample_acc[side]) for side in (0, 1)])
        out["torque"] = float(np.max(np.abs(tau) / torque))
    return out


def _stretch(
    path: np.ndarray,
    times: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    torques: Torques | None,
    torque: np.ndarray | None,
) -> float:
    """The uniform time stretch (>= 1) after which every limit holds on the Hermite."""
    ext = extremes(path, times)
    k2 = 1.0
    if len(ext.velocity):
        k2 = max(k2, float(np.max(ext.velocity / velocity)) ** 2)
        k2 = max(k2, float(np.max(ext.acceleration / acceleration)))
    if torques is not None and torque is not None:
        static = torques(path, np.zeros_like(path), np.zeros_like(path))
        if np.any(np.abs(static) > torque):
            raise _too_heavy(path, static, torque)
        for side in (0, 1):
            dynamic = torques(path, ext.slopes, ext.sample_acc[side]) - static
            room = torque - np.sign(dynamic) * static
            k2 = max(k2, float(np.max(np.abs(dynamic) / np.maximum(room, 1e-9))))
    return math.sqrt(k2) * (1.0 + 1e-6)


def _too_heavy(path: np.ndarray, static: np.ndarray, torque: np.ndarray) -> PlanningError:
    ratio = np.abs(static) / torque
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return PlanningError(
        "payload",
        f"joint {j + 1} cannot hold the load at waypoint {k} of {len(path)}: "
        f"{abs(float(static[k, j])):.0f} of {float(torque[j]):.0f} N m even at rest",
        {"joint": int(j), "waypoint": int(k), "torque_ratio": round(float(ratio[k, j]), 3)},
    )


def parameterise(
    dense: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    torques: Torques | None = None,
    torque: np.ndarray | None = None,
    minimum: float = 0.2,
) -> tuple[np.ndarray, np.ndarray]:
    """Samples and times of the executed trajectory along ``dense`` (rest to rest).

    TOPP-RA runs under the velocity and acceleration limits first; the torques are
    then checked on its result, and only where they would stretch the trajectory by
    more than 2 % does TOPP-RA run again with the torque constraint (the inverse
    dynamics at every grid point), so a heavy load slows the motion where it must.
    """
    dense = np.asarray(dense, dtype=float)
    if torques is None or torque is None:
        return _parameterise(dense, velocity, acceleration, None, None, minimum, False)
    fast = _parameterise(dense, velocity, acceleration, torques, torque, minimum, False)
    kinematic = _stretch(*fast, velocity, acceleration, None, None)
    full = _stretch(*fast, velocity, acceleration, torques, torque)
    if full <= kinematic * 1.02:
        samples, times = fast
        return samples, times * full
    return _parameterise(dense, velocity, acceleration, torques, torque, minimum, True)


def _parameterise(
    dense: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    torques: Torques | None,
    torque: np.ndarray | None,
    minimum: float,
    with_torque: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """TOPP-RA (with the torque constraint or not), sampled; stretched only when
    ``with_torque`` (else the caller stretches)."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    if len(dense) < 2:
        return dense[:1], np.array([0.0])
    steps = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    keep = np.concatenate(([True], steps > 1e-9))
    dense = dense[keep]
    if len(dense) < 2:
        return dense[:1], np.array([0.0])
    ss = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))))
    length = float(ss[-1])
    path = toppra.SplineInterpolator(ss, dense)
    count = int(min(GRID_MAX, max(10, math.ceil(length * GRID_PER_RAD))))
    grid = np.unique(
        np.concatenate((np.linspace(0.0, length, count), ss[:: max(1, len(ss) // count)]))
    )
    grid[-1] = length
    limits = [
        constraint.JointVelocityConstraint(np.stack((-velocity, velocity), axis=1)),
        constraint.JointAccelerationConstraint(np.stack((-acceleration, acceleration), axis=1)),
    ]
    if torques is not None and torque is not None:
        static = torques(dense, np.zeros_like(dense), np.zeros_like(dense))
        if np.any(np.abs(static) > torque):
            raise _too_heavy(dense, static, torque)
    if with_torque and torques is not None and torque is not None:

        def inverse(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
            out: np.ndarray = torques(q, v, a)[0]
            return out

        limits.append(
            constraint.JointTorqueConstraint(
                inverse, np.stack((-torque, torque), axis=1), np.zeros(len(torque))
            )
        )
    instance = algo.TOPPRA(limits, path, gridpoints=grid, parametrizer="ParametrizeSpline")
    trajectory = instance.compute_trajectory(0.0, 0.0)
    if trajectory is None:
        raise PlanningError(
            "timing",
            "no time parameterisation keeps this path within the joint limits",
            {"length": round(length, 4)},
        )
    duration = float(trajectory.duration)
    count = max(2, math.ceil(duration / SAMPLE) + 1)
    times = np.linspace(0.0, duration, count)
    samples = np.asarray(trajectory(times))
    samples[0], samples[-1] = dense[0], dense[-1]
    if times[-1] < minimum:
        times *= minimum / times[-1]
    if with_torque or torques is None:
        times *= _stretch(samples, times, velocity, acceleration, torques, torque)
    return samples, times
