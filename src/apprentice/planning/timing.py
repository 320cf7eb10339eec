"""Time-optimal path parameterisation under joint velocity and acceleration limits.

A discrete TOPP in the spirit of TOPP-RA (Pham & Pham 2018), written for the dense
joint paths the planner produces (waypoints a few centimetres apart): the path
parameter ``s`` is the cumulative joint-space length, ``x = (ds/dt)^2`` its squared
speed at each waypoint and ``u = d^2s/dt^2`` its acceleration. At every waypoint

* velocity:      ``|q'_j| sqrt(x) <= v_j``
* acceleration:  ``|q'_j u + q''_j x| <= a_j``

(``q'``, ``q''`` by finite differences along ``s``). The largest admissible ``x`` per
waypoint comes from a bisection on the acceleration constraints (for a given ``x``
the admissible ``u`` is an interval, non-empty below the bound); a forward pass
accelerates as hard as allowed from rest, a backward pass brakes to rest, and the
minimum of both is the profile. Times follow from ``dt = 2 ds / (sqrt(x_i) +
sqrt(x_i+1))``. Finally the discrete trajectory itself (finite-difference velocities
and accelerations between the waypoints) is checked and, where the discretisation
overshoots, uniformly slowed down, so the returned times never exceed a limit.

Devices without acceleration limits get :func:`time_parameterise` instead:
trapezoidal ramps under the joint speed limits, at rest where the path turns
sharply; :func:`densify` spaces a planned path's waypoints first.
"""

from __future__ import annotations

import math

import numpy as np


def topp(
    path: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, minimum: float = 0.2
) -> np.ndarray:
    """Waypoint times (s) of ``path`` (N x dof), rest to rest, within the joint limits."""
    path = np.asarray(path, dtype=float)
    n = len(path)
    if n == 1:
        return np.array([0.0])
    vel = np.asarray(velocity, dtype=float)
    acc = np.asarray(acceleration, dtype=float)
    steps = np.diff(path, axis=0)
    ds = np.maximum(np.linalg.norm(steps, axis=1), 1e-9)
    tangent = steps / ds[:, None]
    # q' at waypoints: the mean of adjoining segment tangents; q'' from their change
    dq = np.vstack((tangent[:1], (tangent[:-1] + tangent[1:]) / 2.0, tangent[-1:]))
    ddq = np.zeros_like(dq)
    if n > 2:
        mid = (ds[:-1] + ds[1:]) / 2.0
        ddq[1:-1] = (tangent[1:] - tangent[:-1]) / mid[:, None]
    # per joint j: u in [-A_j - w_j x, A_j - w_j x] with A = a / |q'|, w = q'' / q'
    moving = np.abs(dq) > 1e-9
    safe = np.where(moving, dq, 1.0)
    big = 1e12
    amp = np.where(moving, acc[None, :] / np.abs(safe), big)
    slope = np.where(moving, ddq / safe, 0.0)
    # the velocity bound ...
    x_max = np.min(np.where(moving, (vel[None, :] / np.abs(safe)) ** 2, np.inf), axis=1)
    # ... the curvature of joints that do not move along the path ...
    # np.where computes both branches: the masked-out quotients may divide by zero or
    # overflow (ddq of 1e-320), harmlessly
    with np.errstate(divide="ignore", over="ignore"):
        still = np.where(~moving & (np.abs(ddq) > 1e-12), acc[None, :] / np.abs(ddq), np.inf)
    x_max = np.minimum(x_max, np.min(still, axis=1))
    # ... and every pair's intervals must overlap: (w_k - w_j) x <= A_j + A_k
    gap = slope[:, None, :] - slope[:, :, None]
    room = amp[:, :, None] + amp[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        pair = np.where(gap > 1e-12, room / gap, np.inf)
    x_max = np.minimum(x_max, np.min(pair.reshape(n, -1), axis=1))
    x_max = np.minimum(x_max, big)
    amp_l, slope_l = amp.tolist(), slope.tolist()

    def u_hi(i: int, x: float) -> float:
        return float(min(a - w * x for a, w in zip(amp_l[i], slope_l[i], strict=True)))

    def u_lo(i: int, x: float) -> float:
        return float(max(-a - w * x for a, w in zip(amp_l[i], slope_l[i], strict=True)))

    x = [0.0] * n
    limit = x_max.tolist()
    ds_l = ds.tolist()
    for i in range(n - 1):  # forward: accelerate from rest
        x[i + 1] = min(limit[i + 1], x[i] + 2.0 * ds_l[i] * max(u_hi(i, x[i]), 0.0))
    x[-1] = 0.0
    for i in range(n - 2, -1, -1):  # backward: brake to rest
        x[i] = min(x[i], x[i + 1] - 2.0 * ds_l[i] * min(u_lo(i + 1, x[i + 1]), 0.0))
    x[0] = 0.0
    root = np.sqrt(np.maximum(np.array(x), 0.0))
    speed = root[:-1] + root[1:]
    # a lone rest-to-rest segment: bang-bang at its weakest joint
    peak = np.min(acc[None, :] / np.maximum(np.abs(tangent), 1e-12), axis=1)
    dt = np.where(speed > 1e-9, 2.0 * ds / np.maximum(speed, 1e-12), 2.0 * np.sqrt(ds / peak))
    dt = np.maximum(dt, 1e-4)
    dt *= _overshoot(path, dt, vel, acc)
    times = np.concatenate(([0.0], np.cumsum(dt)))
    if times[-1] < minimum:
        times *= minimum / times[-1]
    return times


def _overshoot(path: np.ndarray, dt: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> float:
    """The factor (>= 1) by which ``dt`` must stretch so the discrete trajectory obeys."""
    v, a = finite_differences(path, np.concatenate(([0.0], np.cumsum(dt))))
    ratio_v = float(np.max(np.abs(v) / vel)) if len(v) else 0.0
    ratio_a = float(np.max(np.abs(a) / acc)) if len(a) else 0.0
    return max(1.0, ratio_v, math.sqrt(ratio_a))


def finite_differences(path: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment velocities and waypoint accelerations of a timed path (rest at both ends)."""
    dt = np.diff(times)
    v = np.diff(path, axis=0) / dt[:, None]
    padded = np.vstack((np.zeros((1, path.shape[1])), v, np.zeros((1, path.shape[1]))))
    spans = np.concatenate(([dt[0]], (dt[:-1] + dt[1:]) / 2.0, [dt[-1]]))
    a = np.diff(padded, axis=0) / spans[:, None]
    return v, a


def densify(path: np.ndarray, spacing: float) -> np.ndarray:
    """Linear joint interpolation so that consecutive waypoints differ <= ``spacing``."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        steps = max(1, math.ceil(float(np.max(np.abs(b - a))) / spacing))
        for k in range(1, steps + 1):
            out.append(a + (b - a) * (k / steps))
    return np.array(out)


def _trapezoid(tau: np.ndarray, ramp: float) -> np.ndarray:
    """Times of a rest-to-rest move through cumulative full-speed times ``tau``."""
    total = float(tau[-1])
    accel = 1.0 / ramp  # normalised speed 1 reached after `ramp`
    times = np.zeros(len(tau))
    if total >= ramp:  # ramp up (covers ramp/2 of the distance), cruise, ramp down
        d_ramp = ramp / 2.0
        end = total + ramp
        for k, s in enumerate(tau):
            if s <= d_ramp:
                times[k] = math.sqrt(2.0 * s / accel)
            elif s >= total - d_ramp:
                times[k] = end - math.sqrt(2.0 * max(total - s, 0.0) / accel)
            else:
                times[k] = ramp + (s - d_ramp)
    else:  # triangle
        half = total / 2.0
        peak = math.sqrt(2.0 * half / accel)
        for k, s in enumerate(tau):
            if s <= half:
                times[k] = math.sqrt(2.0 * s / accel)
            else:
                times[k] = 2.0 * peak - math.sqrt(2.0 * max(total - s, 0.0) / accel)
    return times


#: The trajectory comes to rest where the path turns by more than this (rad).
CORNER = 0.35


def time_parameterise(
    path: np.ndarray, speed: np.ndarray, ramp: float = 0.3, minimum: float = 0.2
) -> np.ndarray:
    """Waypoint times: joint speed limits along the path, trapezoidal ramps.

    ``tau`` is the time each piece takes at full speed. The path is split where it
    turns sharply (IK waypoints and OMPL vertices can meet at an angle); each part
    accelerates for ``ramp`` seconds, cruises and comes to rest, so the servos
    never have to reverse a joint at full speed.
    """
    if len(path) == 1:
        return np.array([0.0])
    steps = np.diff(path, axis=0)
    pieces = np.maximum(np.max(np.abs(steps) / speed, axis=1), 1e-4)
    scaled = steps / speed
    norms = np.linalg.norm(scaled, axis=1)
    cuts = [0]
    for k in range(1, len(steps)):
        if norms[k] < 1e-9 or norms[k - 1] < 1e-9:
            continue
        cos = float(np.dot(scaled[k], scaled[k - 1]) / (norms[k] * norms[k - 1]))
        if cos < math.cos(CORNER):
            cuts.append(k)
    cuts.append(len(steps))
    times = np.zeros(len(path))
    offset = 0.0
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        tau = np.concatenate(([0.0], np.cumsum(pieces[a:b])))
        part = _trapezoid(tau, ramp)
        times[a : b + 1] = offset + part
        offset = float(times[b])
    for k in range(1, len(times)):
        times[k] = max(times[k], times[k - 1] + 1e-3)
    if times[-1] < minimum:
        times *= minimum / times[-1]
    return times
