"""Robot drives and clock timestamps: a unicycle with piecewise-constant controls.

The pose is exact in closed form at any time (no numerical integration error), so
ground truth can be evaluated at every overhead and onboard timestamp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray, IntArray
from labeltools.errors import ParameterError
from labeltools.geometry import angle_diff, wrap_angle

__all__ = ["LEAD_NS", "Trajectory", "frame_times", "make_trajectory"]

#: The trajectory starts this long before the first overhead frame.
LEAD_NS = 250_000_000

_FloatLike = float | npt.ArrayLike


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A unicycle trajectory with controls held constant over each ``step_ns``.

    ``x, y, theta`` (K + 1) are the states at ``k * step_ns`` (theta unwrapped);
    ``v`` (mm/s) and ``omega`` (rad/s) (K) are held during step k, so the pose at any
    time is exact in closed form (:meth:`pose_at`). Time 0 is the trajectory start.
    """

    step_ns: int
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    v: FloatArray
    omega: FloatArray
    lead_ns: int = LEAD_NS
    """Margin before the first sample the trajectory was sized for."""

    @property
    def duration_ns(self) -> int:
        return int(self.step_ns * len(self.v))

    def sample_times(self, n: int, *, rate_hz: float) -> IntArray:
        """Times (ns since the start) of ``n`` samples at ``rate_hz``, from ``lead_ns``."""
        return np.int64(self.lead_ns) + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)

    def _index(self, t_ns: npt.ArrayLike) -> tuple[IntArray, FloatArray]:
        t = np.asarray(t_ns, dtype=np.int64)
        if np.any(t < 0) or np.any(t > self.duration_ns):
            raise ValueError(
                f"times outside the trajectory [0, {self.duration_ns}] ns: "
                f"{int(t.min())}..{int(t.max())}"
            )
        k = np.minimum(t // self.step_ns, len(self.v) - 1)
        tau = (t - k * self.step_ns).astype(np.float64) * 1e-9
        return k, tau

    def pose_at(self, t_ns: npt.ArrayLike) -> FloatArray:
        """Exact poses (N, 3) ``x, y, yaw`` at times ``t_ns`` (ns since the start)."""
        k, tau = self._index(t_ns)
        x, y, th = _arc(self.x[k], self.y[k], self.theta[k], v=self.v[k], w=self.omega[k], tau=tau)
        return np.column_stack([x, y, wrap_angle(th)])

    def velocity_at(self, t_ns: npt.ArrayLike) -> FloatArray:
        """Speed (mm/s) and yaw rate (rad/s), shape (N, 2), at times ``t_ns``."""
        k, _ = self._index(t_ns)
        return np.column_stack([self.v[k], self.omega[k]])


def _arc(
    x: _FloatLike, y: _FloatLike, th: _FloatLike, *, v: _FloatLike, w: _FloatLike, tau: _FloatLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Integrate constant (v, w) for ``tau`` seconds (chord of the arc, exact)."""
    x, y, th = np.asarray(x), np.asarray(y), np.asarray(th)
    dth = np.asarray(w) * np.asarray(tau)
    chord = np.asarray(v) * np.asarray(tau) * np.sinc(dth / (2.0 * np.pi))
    mid = th + dth / 2.0
    return x + chord * np.cos(mid), y + chord * np.sin(mid), th + dth


def _advance(
    x: float, y: float, th: float, v: float, w: float, tau: float
) -> tuple[float, float, float]:
    """:func:`_arc` of one state, as floats: the same operations without array overhead.

    NumPy's ``sin`` and ``cos`` (not :mod:`math`'s, which may round differently) on the
    same operands, and ``sinc`` spelt out (``sin(pi u) / (pi u)``, 1 at 0), so the same
    numbers: a trajectory takes one step per 2 ms.
    """
    dth = w * tau
    arg = np.pi * (dth / (2.0 * np.pi))
    sinc = float(np.sin(arg)) / arg if arg != 0.0 else 1.0
    chord = v * tau * sinc
    mid = th + dth / 2.0
    return x + chord * float(np.cos(mid)), y + chord * float(np.sin(mid)), th + dth


def _advance_reference(
    x: float, y: float, th: float, v: float, w: float, tau: float
) -> tuple[float, float, float]:
    """:func:`_advance` through :func:`_arc` (the baseline of ``benchmarks/bench_synth.py``)."""
    nx, ny, nth = _arc(x, y, th, v=v, w=w, tau=tau)
    return float(nx), float(ny), float(nth)


class _Region:
    """Where the robot may be: a rectangle minus keep-out discs."""

    def __init__(
        self,
        bounds: tuple[float, float, float, float],
        keep_out: Sequence[tuple[float, float, float]],
    ) -> None:
        self.bounds = bounds
        self.keep_out = [(float(a), float(b), float(r) ** 2) for a, b, r in keep_out]
        self._discs = [(float(a), float(b), float(r)) for a, b, r in keep_out]

    def inside(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return False
        return all((x - a) ** 2 + (y - b) ** 2 >= r2 for a, b, r2 in self.keep_out)

    def clear(self, x: float, y: float, heading: float, dist: float, curv: float = 0.0) -> bool:
        """Whether the path of length ``dist`` with curvature ``curv`` (1/mm) stays inside.

        The answer of :meth:`_clear_reference` (drawing a trajectory spends most of its time
        here), by cheaper steps: the same points by the same arithmetic (on a straight path
        the heading's sine and cosine taken once, as ``turn`` is zero at every point), the
        bounds tested on their extremes, and a disc tested point by point only when the
        box around the points comes near it.
        """
        if self._far_from_edges(x, y, dist):
            return True
        n = max(2, math.ceil(dist / 15.0))
        if curv == 0.0:
            c, sn = math.cos(heading + 0.0), math.sin(heading + 0.0)
            steps = [dist * i / n for i in range(n + 1)]
            px, py = [x + s * c for s in steps], [y + s * sn for s in steps]
        else:
            px, py = [], []
            for i in range(n + 1):
                s = dist * i / n
                turn = curv * s
                chord = s * math.sin(turn / 2) / (turn / 2) if abs(turn) > 1e-9 else s
                mid = heading + turn / 2
                px.append(x + chord * math.cos(mid))
                py.append(y + chord * math.sin(mid))
        return self._all_inside(px, py)

    def _far_from_edges(self, x: float, y: float, dist: float) -> bool:
        """Whether every point within ``dist`` of (x, y) is inside, by a margin.

        Every point of a path of length ``dist`` from (x, y) is that close; the margin
        (a micrometre, relative 1e-9) is far above the rounding error of the points.
        """
        x0, y0, x1, y1 = self.bounds
        reach = dist + 1e-3
        if not (x0 + reach <= x <= x1 - reach and y0 + reach <= y <= y1 - reach):
            return False
        return all(
            (x - a) ** 2 + (y - b) ** 2 >= (r + reach) ** 2 * (1.0 + 1e-9)
            for a, b, r in self._discs
        )

    def _all_inside(self, px: list[float], py: list[float]) -> bool:
        """Whether :meth:`inside` holds at every point (``px[i]``, ``py[i]``)."""
        if not math.isfinite(sum(px) + sum(py)):
            return False  # a NaN point is outside; min and max would skip it
        x0, y0, x1, y1 = self.bounds
        lox, hix, loy, hiy = min(px), max(px), min(py), max(py)
        if not (x0 <= lox and hix <= x1 and y0 <= loy and hiy <= y1):
            return False
        for a, b, r2 in self.keep_out:
            dx, dy = max(lox - a, 0.0, a - hix), max(loy - b, 0.0, b - hiy)
            # The box is this far from the centre: with a margin far above rounding
            # error, every point's own test passes, so none needs running.
            if dx * dx + dy * dy >= r2 * (1.0 + 1e-9):
                continue
            for qx, qy in zip(px, py, strict=True):
                if not ((qx - a) ** 2 + (qy - b) ** 2 >= r2):
                    return False
        return True

    def _clear_reference(
        self, x: float, y: float, heading: float, dist: float, curv: float = 0.0
    ) -> bool:
        """:meth:`clear` the straightforward way (its specification, and the baseline of
        ``benchmarks/bench_synth.py``)."""
        n = max(2, math.ceil(dist / 15.0))
        for i in range(n + 1):
            s = dist * i / n
            turn = curv * s
            chord = s * math.sin(turn / 2) / (turn / 2) if abs(turn) > 1e-9 else s
            mid = heading + turn / 2
            if not self.inside(x + chord * math.cos(mid), y + chord * math.sin(mid)):
                return False
        return True


_FORWARD, _BRAKE_TURN, _TURN, _BRAKE_LINGER, _LINGER, _ARC = range(6)


def make_trajectory(
    rng: np.random.Generator,
    n: int,
    *,
    rate_hz: float = 30.0,
    bounds: tuple[float, float, float, float] = (140.0, 140.0, 1060.0, 760.0),
    keep_out: Sequence[tuple[float, float, float]] = (),
    speed: tuple[float, float] = (100.0, 300.0),
    max_accel: float = 400.0,
    max_yaw_rate: float = 2.5,
    max_yaw_accel: float = 8.0,
    linger_every_s: float = 10.0,
    lead_ns: int = LEAD_NS,
    step_ns: int = 2_000_000,
) -> Trajectory:
    """A cleaning-pattern drive long enough for ``n`` samples at ``rate_hz``.

    The robot drives forward at a cruise speed drawn from ``speed`` (mm/s) with a gently
    wandering yaw rate. Nearing the edge of ``bounds`` (x0, y0, x1, y1) or a ``keep_out``
    disc (x, y, radius) it turns on an arc while driving if one is clear; otherwise it
    brakes and turns in place by 45-180 degrees to a heading with 300 mm of clear path.
    Now and then it lingers (stops for 0.7-2.5 s, half the time
    rotating in place). Speed and yaw rate are rate-limited by ``max_accel`` (mm/s^2) and
    ``max_yaw_accel`` (rad/s^2). The trajectory covers ``lead_ns`` before the first sample
    and after the last: sample ``i`` is at ``lead_ns + i / rate_hz``.
    """
    if n < 1:
        raise ParameterError(f"n must be at least 1, got {n}")
    region = _Region(bounds, keep_out)
    dt = step_ns * 1e-9
    span_ns = round((n - 1) * 1e9 / rate_hz) + 2 * lead_ns
    steps = max(1, math.ceil(span_ns / step_ns))
    xs, ys, ths = np.empty(steps + 1), np.empty(steps + 1), np.empty(steps + 1)
    vs, ws = np.empty(steps), np.empty(steps)
    go_dist = 300.0
    x, y, th = _start_pose(rng, region, go_dist)
    v = w = 0.0
    mode = _FORWARD
    cruise = float(rng.uniform(*speed))
    next_cruise = float(rng.uniform(2.0, 5.0))
    wander, next_wander = 0.0, 0.0
    wander_sd, wander_tau = 0.12, 1.5
    next_linger = float(rng.exponential(linger_every_s))
    target, linger_end, settling = th, 0.0, False
    arc_curv, arc_speed = 0.0, 0.0
    a_dv, a_dw = max_accel * dt, max_yaw_accel * dt
    for k in range(steps):
        t = k * dt
        if mode in (_FORWARD, _ARC):
            if t >= next_cruise:
                cruise = float(rng.uniform(*speed))
                next_cruise = t + float(rng.uniform(2.0, 5.0))
            if t >= next_wander:
                decay = math.exp(-0.1 / wander_tau)
                wander = wander * decay + wander_sd * math.sqrt(1 - decay**2) * float(
                    rng.standard_normal()
                )
                next_wander = t + 0.1
            look = v * v / (2.0 * max_accel) + 2.0 * v * dt + 30.0
            # Brake if the planned path (straight, or the arc of a turn) or the current arc
            # would leave the region.
            curv = w / v if v > 1.0 else 0.0
            plan = arc_curv if mode == _ARC else 0.0
            if not (region.clear(x, y, th, look, plan) and region.clear(x, y, th, look, curv)):
                mode = _BRAKE_TURN
            elif (
                mode == _FORWARD
                and k % 10 == 0
                and v > 80.0
                and not region.clear(x, y, th, look + 100.0)
            ):
                arc = _plan_arc(rng, region, x, y, th)
                if arc is not None:
                    mode, settling = _ARC, False
                    arc_curv, target = arc
                    arc_speed = min(max(v, 100.0), 180.0)
            elif mode == _FORWARD and t >= next_linger:
                mode = _BRAKE_LINGER
        v_t, w_t = 0.0, 0.0
        if mode == _FORWARD:
            lim = 0.5 * max_yaw_rate
            v_t, w_t = cruise, min(lim, max(-lim, wander))
        elif mode == _ARC:
            # A turn while driving: hold the planned curvature until the heading is reached.
            v_t, w_t = arc_speed, min(max_yaw_rate, max(-max_yaw_rate, v * arc_curv))
            if (target - th) * arc_curv <= 0.02 * abs(arc_curv):
                mode, wander = _FORWARD, 0.0
        elif mode in (_BRAKE_TURN, _BRAKE_LINGER) and v == 0.0 and w == 0.0:
            settling = False
            if mode == _BRAKE_TURN:
                target = th + float(
                    angle_diff(_choose_heading(rng, region, x, y, th=th, go=go_dist), th)
                )
                mode = _TURN
            else:
                mode = _LINGER
                linger_end = t + float(rng.uniform(0.7, 2.5))
                spin = float(rng.uniform(0.6, 2.6)) * (1.0 if rng.random() < 0.5 else -1.0)
                target = th + (spin if rng.random() < 0.5 else 0.0)
        if mode in (_TURN, _LINGER):
            rem = target - th
            if abs(rem) <= 2e-3:
                settling = True
            if not settling:
                w_t = math.copysign(
                    min(max_yaw_rate, math.sqrt(1.6 * max_yaw_accel * abs(rem))), rem
                )
            elif w == 0.0 and (mode == _TURN or t >= linger_end):
                if mode == _LINGER:
                    next_linger = t + float(rng.exponential(linger_every_s))
                mode = _FORWARD if region.clear(x, y, th, go_dist) else _BRAKE_TURN
        v += min(a_dv, max(-a_dv, v_t - v))
        w += min(a_dw, max(-a_dw, w_t - w))
        xs[k], ys[k], ths[k], vs[k], ws[k] = x, y, th, v, w
        x, y, th = _advance(x, y, th, v, w, dt)
    xs[steps], ys[steps], ths[steps] = x, y, th
    return Trajectory(step_ns=step_ns, x=xs, y=ys, theta=ths, v=vs, omega=ws, lead_ns=lead_ns)


def _start_pose(rng: np.random.Generator, region: _Region, go: float) -> tuple[float, float, float]:
    x0, y0, x1, y1 = region.bounds
    for _ in range(10_000):
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        th = float(rng.uniform(-math.pi, math.pi))
        if region.inside(x, y) and region.clear(x, y, th, go):
            return x, y, th
    raise ParameterError(f"no room to drive in bounds {region.bounds} with keep-out discs")


def _plan_arc(
    rng: np.random.Generator, region: _Region, x: float, y: float, th: float
) -> tuple[float, float] | None:
    """A clear turn while driving: (curvature 1/mm, target heading), or None."""
    for _ in range(6):
        radius = float(rng.uniform(80.0, 160.0))
        turn = float(rng.uniform(math.radians(90), math.radians(170)))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        # Also check a wider arc: the yaw rate needs a moment to build up.
        if all(region.clear(x, y, th, turn * r + 60.0, sign / r) for r in (radius, 1.25 * radius)):
            return sign / radius, th + sign * turn
    return None


def _choose_heading(
    rng: np.random.Generator, region: _Region, x: float, y: float, *, th: float, go: float
) -> float:
    """A clear heading after a wall: a random bounce, turning 45-180 degrees either way."""
    for _ in range(60):
        turn = float(rng.uniform(math.pi / 4, math.pi)) * (1.0 if rng.random() < 0.5 else -1.0)
        if region.clear(x, y, th + turn, go):
            return th + turn
    x0, y0, x1, y1 = region.bounds
    return math.atan2((y0 + y1) / 2 - y, (x0 + x1) / 2 - x)


def frame_times(
    rng: np.random.Generator,
    n: int,
    *,
    fps: float,
    t0_ns: int,
    jitter_ns: float = 800_000.0,
) -> IntArray:
    """Timestamps (int64 ns) of ``n`` frames at ``fps`` from ``t0_ns``, with Gaussian jitter.

    Jitter is clipped to a quarter period, so timestamps always increase.
    """
    period = 1e9 / fps
    nominal = np.round(np.arange(n) * period).astype(np.int64)
    lim = min(3.0 * jitter_ns, period / 4.0)
    jitter = np.clip(rng.normal(0.0, jitter_ns, n), -lim, lim) if jitter_ns > 0 else np.zeros(n)
    return np.int64(t0_ns) + nominal + np.round(jitter).astype(np.int64)
