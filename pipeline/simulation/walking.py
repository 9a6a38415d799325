"""A synthesized walk of the planar 7-segment model with exact ground reactions and joint torques.

How the motion is built (every piece C², so q, q̇, q̈ are continuous and known analytically):

* **Stance knee by program.** From IC to the contralateral IC the stance knee runs a smooth,
  normal-shaped program (:data:`STANCE_KNEE_PROGRAM`, a C² piecewise quintic through states at
  the landmarks of METHODS §12 and Perry & Burnfield 2010, ch. 4): 7° at IC, flexing at 150°/s
  to the loading-response peak of 21° at 14 %, straightening to 5° at 38 % (terminal stance);
  after the contralateral IC the trailing knee follows from the two-link inverse kinematics of
  its leg and flexes to ≈ 34° at FO.
* **Hip height from the stance leg.** The hip height is not a free function: from foot flat until
  just before the contralateral IC it is where the leg that struck last puts it,
  y = A_y + √(r(κ)² − (A_x − x)²) with r(κ)² = L₁² + L₂² + 2 L₁ L₂ cos κ (the "vault" over the
  stance ankle A; Winter 2009 §4 for the segment chain). Around each IC (from
  :data:`BRIDGE_BEFORE_IC_FRACTION` before it to the new stance foot's foot flat) a quintic
  bridges the two vaults, C² at both ends.
* **Stance feet** roll without slip through Perry's three rockers. Heel rocker (IC to foot flat
  at :data:`FOOT_FLAT_FRACTION`): the foot turns about the heel's sole point by whatever angle
  puts the ankle at the leg's programmed reach from the bridged hip (a circle–circle
  intersection, differentiated twice), so the knee keeps its program and the foot lands ≈ 21°
  toe up and comes flat C²; flat until heel off (30 %); forefoot rocker about the sole point
  under the 2nd metatarsal head to :data:`FOOT_ANGLE_FO_RAD` (57° heel up) at FO (60 %). The
  pivot never moves, so stance slip is zero by construction.
* **Swing legs** in joint space: thigh angle, knee flexion and ankle angle each run as one quintic
  interpolating spline (C⁴, no via-point kinks) from their state at FO to their state at the
  next IC in position and rate, through the knots of :data:`SWING_KNOTS` (knee peak 62° at 72 %
  of the cycle, the ankle plantarflexed just after FO and held near neutral from 70 % of the
  cycle until the landing); the stance accelerations at FO and IC (up to ≈ 500 rad/s² for the
  landing foot, whose heel rocker starts at ≈ 9 rad/s) are joined by short ramps
  (:func:`_acceleration_ramp`, :data:`LIFT_AND_LANDING_FRACTION` of the cycle) that move the
  joint by well under a degree.
* **The horizontal hip motion is solved for the COP** (:func:`solve_program`): in single support
  the GRF is exact from whole-body Newton and its centre of pressure (COP) follows from the
  whole-body moment equation, so the motion decides where the COP is. The hip's Fourier
  coefficients (:data:`N_HARMONICS` of the step frequency) are fitted by least squares
  (Levenberg–Marquardt) so that the whole-body COP follows :func:`cop_target` (heel → toe in
  single support, trailing toe → leading heel in double support). The HAT stays nearly upright
  with a small oscillation.
* **Double support.** The totals are still exact; they are split between the feet by the
  smooth-transition assumption of Ren, Jones & Howard (2008, METHODS §8.4): the trailing foot's
  anterior force is its value at contralateral IC times f_ap(t) = k₁ exp(−(2(t − T_ds/3)/T_ds)²)
  − 2k₂ t/T_ds, its vertical force and its moment times f_v(t) = exp(−(2t/T_ds)³) (here
  normalised as (f_v − f_v(T_ds)) / (1 − f_v(T_ds)) so that it reaches zero exactly at FO, a
  change of 3·10⁻⁴ of the load), its anterior force held within |F_x| ≤ μ F_y
  (:data:`FRICTION_COEFFICIENT`) as it unloads; the leading foot takes the remainder. Scaling
  vertical force and moment by the same f_v keeps the trailing COP where it was at
  contralateral IC. Where the remainder would pull on the leading foot (early in double
  support), the trailing foot carries the whole load instead.
* **Torques.** τ from M q̈ + h = B τ + Σ J_cᵀ λ by least squares over the nine rows with λ = the
  GRF at its COP (:meth:`PlanarModel.inverse_dynamics`); the residual is zero to rounding because
  the loads satisfy the whole-body equations by construction.

What the defaults (1.2 m/s, 110 steps/min, 75 kg, 1.78 m) give against METHODS §12 (angles at
IC, in loading response and in swing, GRF humps, peak moments, the torques' spectra, the feet's
clearance, the whole-body COP against its target) is held by tests/test_simulation_walk.py; the
figures measured when the defaults were chosen are in bench/figures.md. The forward simulation
(:mod:`.forward`) needs its ω_n = 25 rad/s default to track this walk.

Known limitations. The rigid heel turns fast at IC (≈ 8.7 rad/s). This is geometry, not a choice
of program: at IC the hip is ≈ 0.3 m behind the landing ankle and moves forward at ≈ 1.3 m/s, so
the hip–ankle distance shrinks at ≈ 0.4 m/s; the knee, nearly straight, shortens the leg by only
L₁L₂ sin κ κ̇ / r (≈ 0.07 m/s at 7° and 150°/s), and the heel pad, which takes up the rest in a
real foot, is not modelled, so the foot must turn about its heel at (0.4 − 0.07) / 0.04 m ≈ 8 rad/s.
Landing slower (a programmed heel rocker from 15° toe up at 3–6 rad/s, with the hip height then
following the landing leg) forces the hip to drop ≈ 20 mm in the last 5–10 % of single support
and gave vertical GRF swings of ± 0.5 body weight and knee moments of 2 N·m/kg, so it was not
kept. Hence the landing foot's ankle is ≈ 6° dorsiflexed at IC (normal ≈ 0°), its dorsiflexor
moment in loading response (−1.0 N·m/kg) is about three times normal, and the swing ankle, which
must bring the foot down turning toe-down at that rate, dorsiflexes from ≈ 3° at 91 % to ≈ 15° at
97 %. The knee is still flexing only slowly at FO (42°/s; normal ≈ 300°/s). The heel comes
within 5 mm of the floor at 91 % and 3 mm at 92 %, so Zeni's kinematic IC (heel furthest forward
of the pelvis) falls early. With one hip point and no pelvic rotation the stance hip balances the
swing leg's hip torque through the HAT, so its extensor peak comes at 21 % (normal: at 2 %). The
ankle plantarflexor peak (1.61 N·m/kg) is inside Schwartz's mean ± 2 SD, just above CGM23's
(1.58). At 1.3 m/s (the step 5.5 cm longer) the same programs solve but the trailing knee
reaches only ≈ 28° at FO, the ankle lands 11° dorsiflexed and the hip moments rise to ≈
1.9/−2.1 N·m/kg.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from scipy.interpolate import BPoly, make_interp_spline

from ..model.geometry import direction
from ..model.trial import SIDES, GaitEvent
from .model import ANGLE_INDEX, JOINT_SEGMENTS, N_Q, SIDE_JOINTS, PlanarModel, rotate

STANCE_FRACTION = 0.60  # foot off, fraction of the gait cycle
DOUBLE_SUPPORT_FRACTION = 0.10  # each double support
FOOT_FLAT_FRACTION = 0.105  # end of the heel rocker (loading response, Perry & Burnfield 2010)
HEEL_OFF_FRACTION = 0.30
FOOT_ANGLE_FO_RAD = np.deg2rad(-57.0)  # toe down at FO
BRIDGE_BEFORE_IC_FRACTION = 0.05  # the hip height's bridge starts this long before each IC
LIFT_AND_LANDING_FRACTION = 0.10  # swing accelerations join the stance ones within this time
# Swing knots (fraction of swing u, value; ``ic`` holds the next IC's angles), METHODS §12: the
# thigh is within 4° of its IC angle by mid-swing and 1° at 92 % of the cycle (u = 0.8); the
# knee peaks near 62° at 72 % of the cycle (u = 0.3) and is nearly straight at 95 % (u =
# 0.875); the ankle plantarflexes to 18° just after FO (u = 0.1), is near neutral (θ_foot −
# θ_shank = 94–95°) from 74 % to 84 % of the cycle (u = 0.35–0.6) and 6° more dorsiflexed than
# at IC at 96 % (u = 0.9), so that the foot, which lands turning toe-down, comes onto the floor
# heel first, not through it.
SWING_KNOTS = {
    "thigh": (
        (0.50, lambda ic: ic["thigh"] - np.deg2rad(4.0)),
        (0.80, lambda ic: ic["thigh"] - np.deg2rad(1.0)),
    ),
    "knee": (
        (0.30, lambda ic: np.deg2rad(62.0)),
        (0.50, lambda ic: np.deg2rad(52.0)),
        (0.70, lambda ic: np.deg2rad(25.0)),
        (0.875, lambda ic: np.deg2rad(5.0)),
    ),
    "ankle": (
        (0.10, lambda ic: np.deg2rad(90.0 - 18.0)),
        (0.35, lambda ic: np.deg2rad(90.0 + 5.0)),
        (0.60, lambda ic: np.deg2rad(90.0 + 4.0)),
        (0.90, lambda ic: ic["ankle"] + np.deg2rad(6.0)),
    ),
}
# Stance knee from IC to the contralateral IC (METHODS §12; Perry & Burnfield 2010): (fraction
# of the cycle, flexion deg, its rate deg/s, its acceleration deg/s²) at IC, at the
# loading-response peak, at the terminal-stance minimum and where the hip's bridge to the next
# step begins (:data:`BRIDGE_BEFORE_IC_FRACTION` before the contralateral IC).
STANCE_KNEE_PROGRAM = (
    (0.0, 7.0, 150.0, 0.0),
    (0.14, 21.0, 0.0, -2500.0),
    (0.38, 5.0, 0.0, 1500.0),
    (0.45, 12.0, 150.0, 1000.0),
)
HAT_LEAN_RAD = np.deg2rad(0.0)  # forward lean of hips → head top from vertical
HAT_SWAY_RAD = np.deg2rad(1.0)  # amplitude of its oscillation at the step frequency

FRICTION_COEFFICIENT = 0.5  # bound on |F_x| / F_y of the unloading trailing foot
# Ren, Jones & Howard (2008) transition constants.
_K1 = np.exp(4.0 / 9.0)
_K2 = _K1 * np.exp(-16.0 / 9.0) / 2.0


def transition_anterior(t: np.ndarray, t_ds: float) -> np.ndarray:
    """Ren et al. (2008) anterior transition f_ap(t): 1 at t = 0, 0 at t = T_ds."""
    return _K1 * np.exp(-((2.0 * (t - t_ds / 3.0) / t_ds) ** 2)) - 2.0 * _K2 * t / t_ds


def transition_vertical(t: np.ndarray, t_ds: float) -> np.ndarray:
    """Ren et al. (2008) vertical transition exp(−(2t/T_ds)³), shifted to reach 0 at T_ds."""
    end = np.exp(-8.0)
    return (np.exp(-((2.0 * t / t_ds) ** 3)) - end) / (1.0 - end)


# ---- smooth pieces --------------------------------------------------------------------------


def _quintic_program(
    start: np.ndarray,
    end: np.ndarray,
    knots: tuple[tuple[float, float], ...],
    duration: float,
    u: np.ndarray,
) -> np.ndarray:
    """Quintic interpolating spline in time from ``start`` to ``end`` (pos, vel, acc at u = 0 and
    u = 1, so it joins the neighbouring motion C²) through the ``knots`` (u_i, value), u = time /
    duration; C⁴ between the ends (no via-point kinks). Returns (3, N): position, velocity,
    acceleration.
    """
    times = np.array([0.0, *(f for f, _ in knots), 1.0]) * duration
    values = np.array([start[0], *(v for _, v in knots), end[0]])
    spline = make_interp_spline(
        times,
        values,
        k=5,
        bc_type=([(1, start[1]), (2, start[2])], [(1, end[1]), (2, end[2])]),
    )
    s = u * duration
    return np.stack([spline(s), spline(s, 1), spline(s, 2)])


def _acceleration_ramp(acc: float, s: np.ndarray, window: float) -> np.ndarray:
    """a φ(s) and its derivatives in s (3, N): φ = w² u² (1 − u)³ / 2 with u = s / w on
    [0, w], zero beyond, so φ(0) = φ′(0) = 0, φ″(0) = 1 and φ is C² at u = 1: it adds the
    acceleration ``acc`` at s = 0 and fades out within the window w, moving the coordinate by
    at most 0.017 a w²."""
    u = np.clip(np.asarray(s, dtype=float) / window, 0.0, 1.0)
    shape = Polynomial([0.0, 0.0, 0.5]) * Polynomial([1.0, -1.0]) ** 3
    return acc * np.stack([window**2 * shape(u), window * shape.deriv(1)(u), shape.deriv(2)(u)])


def _fourier(t: np.ndarray, omega: float, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Σ_k cos_k cos(kωt) + sin_k sin(kωt) and its two time derivatives, (3, N)."""
    out = np.zeros((3, t.size))
    for k, (a, b) in enumerate(zip(cos, sin, strict=True), start=1):
        w = k * omega
        c, s = np.cos(w * t), np.sin(w * t)
        out += np.stack([a * c + b * s, w * (-a * s + b * c), -(w**2) * (a * c + b * s)])
    return out


def _reach(model: PlanarModel, knee: np.ndarray) -> np.ndarray:
    """Hip–ankle distance of a leg with knee flexion κ (3, N): (r², r ṙ, r r̈ + ṙ²) from the law
    of cosines r² = L₁² + L₂² + 2 L₁ L₂ cos κ, differentiated twice."""
    l1, l2 = model.length("thigh"), model.length("shank")
    k, kd, kdd = knee
    c = l1 * l2
    return np.stack(
        [
            l1**2 + l2**2 + 2 * c * np.cos(k),
            -c * np.sin(k) * kd,
            -c * (np.cos(k) * kd**2 + np.sin(k) * kdd),
        ]
    )


def _leg_height(
    model: PlanarModel, hip_x: np.ndarray, ankle: np.ndarray, knee: np.ndarray
) -> np.ndarray:
    """Hip height (3, N) over a stance ankle (3, N, 2) for the hip's x (3, N) and knee flexion
    κ (3, N), each with two time derivatives: y = A_y + s, s = √(r² − d²), d = A_x − x, so
    s ṡ = r ṙ − d ḋ and s s̈ + ṡ² = r r̈ + ṙ² − d d̈ − ḋ²."""
    r2, r_rd, r_rdd = _reach(model, knee)
    d = ankle[..., 0] - hip_x
    s = np.sqrt(r2 - d[0] ** 2)
    sd = (r_rd - d[0] * d[1]) / s
    sdd = (r_rdd - d[0] * d[2] - d[1] ** 2 - sd**2) / s
    return ankle[..., 1] + np.stack([s, sd, sdd])


def _quintic_bridge(
    start: np.ndarray, end: np.ndarray, duration: float, s: np.ndarray
) -> np.ndarray:
    """The quintic in time s ∈ [0, duration] with the given (pos, vel, acc) at both ends, each
    (3, N); returns (3, N)."""
    h = duration
    p0, v0, a0 = start
    p1, v1, a1 = end
    # Coefficients of p0 + v0 s + a0 s²/2 + c3 s³ + c4 s⁴ + c5 s⁵ matching the end state.
    e0 = p1 - (p0 + v0 * h + a0 * h**2 / 2)
    e1 = v1 - (v0 + a0 * h)
    e2 = a1 - a0
    c3 = (10 * e0 - 4 * e1 * h + e2 * h**2 / 2) / h**3
    c4 = (-15 * e0 + 7 * e1 * h - e2 * h**2) / h**4
    c5 = (6 * e0 - 3 * e1 * h + e2 * h**2 / 2) / h**5
    return np.stack(
        [
            p0 + v0 * s + a0 * s**2 / 2 + c3 * s**3 + c4 * s**4 + c5 * s**5,
            v0 + a0 * s + 3 * c3 * s**2 + 4 * c4 * s**3 + 5 * c5 * s**4,
            a0 + 6 * c3 * s + 12 * c4 * s**2 + 20 * c5 * s**3,
        ]
    )


# ---- the gait program -----------------------------------------------------------------------


@dataclass
class GaitProgram:
    """The analytic walk: evaluates q, q̇, q̈ at any time (right IC at t = 0, heel at x = 0).

    ``hip_x_coef`` = (mean offset, cos coefficients…, sin coefficients…) of the horizontal hip
    motion beyond v t, in harmonics of the step frequency (left and right are symmetric); the
    hip height follows from the stance legs (:meth:`hip`).
    """

    model: PlanarModel
    speed_m_s: float
    stride_time_s: float
    hip_x_coef: np.ndarray
    allow_stretch: bool = False  # while solving the program: clip instead of failing

    @property
    def stride_length_m(self) -> float:
        return self.speed_m_s * self.stride_time_s

    @property
    def step_omega(self) -> float:
        return 4 * np.pi / self.stride_time_s

    def side_offset_s(self, side: str) -> float:
        """Time of the side's first IC (right at 0, left half a stride later)."""
        return 0.0 if side == "r" else self.stride_time_s / 2

    def _since_ic(self, t: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(stride index, time since that stride's IC) of ``side`` at times t."""
        since = np.asarray(t, dtype=float) - self.side_offset_s(side)
        stride = np.floor(since / self.stride_time_s + 1e-9)  # an IC instant starts its stride
        return stride, np.maximum(since - stride * self.stride_time_s, 0.0)

    def in_stance(self, t: np.ndarray, side: str) -> np.ndarray:
        """True from IC to FO of ``side``."""
        return self._since_ic(t, side)[1] <= STANCE_FRACTION * self.stride_time_s

    # ---- feet --------------------------------------------------------------------------------

    def _heel_x(self, stride: np.ndarray, side: str) -> np.ndarray:
        """x of the side's heel sole point during the given stride (the step's contact point)."""
        return stride * self.stride_length_m + (self.stride_length_m / 2 if side == "l" else 0.0)

    def _flat_or_forefoot(self, tau: np.ndarray) -> np.ndarray:
        """Foot angle (3, N) from foot flat to FO (``tau`` since IC): flat until heel off, then
        θ_FO w³ (C² at heel off; at FO turning at 3 θ_FO / rocker duration)."""
        t_cycle = self.stride_time_s
        t_ho, t_fo = HEEL_OFF_FRACTION * t_cycle, STANCE_FRACTION * t_cycle
        dur = t_fo - t_ho
        w = np.clip((tau - t_ho) / dur, 0, 1)
        return FOOT_ANGLE_FO_RAD * np.stack([w**3, 3 * w**2 / dur, 6 * w / dur**2])

    def _heel_rocker(self, hip: np.ndarray, knee: np.ndarray, heel: np.ndarray) -> np.ndarray:
        """Foot angle (3, N) in the heel rocker: the foot turns about its heel sole point (at
        ``heel`` (N, 2), fixed) so that the ankle A = heel + R(θ) b (b = AJC − heel sole, foot
        frame) lies at the leg's reach r(κ) from the hip P (3, N, 2): D·R(θ) b = m with D = heel −
        P and m = (r² − |D|² − |b|²) / 2, differentiated twice for the rates."""
        b = -np.asarray(self.model.foot.heel_sole_m, dtype=float)
        r2, r_rd, r_rdd = _reach(self.model, knee)
        d, dd, ddd = heel - hip[0], -hip[1], -hip[2]
        m = (r2 - np.sum(d * d, axis=-1) - b @ b) / 2
        md = r_rd - np.sum(d * dd, axis=-1)
        mdd = r_rdd - np.sum(dd * dd, axis=-1) - np.sum(d * ddd, axis=-1)
        # D·R(θ) b = |D||b| cos(θ + β − δ), β = ∠b, δ = ∠D; the root with the ankle in front of
        # the heel (the foot toe up, turning down to flat).
        beta, delta = np.arctan2(b[1], b[0]), np.arctan2(d[:, 1], d[:, 0])
        cos_angle = m / (np.hypot(d[:, 0], d[:, 1]) * np.hypot(*b))
        if np.any(np.abs(cos_angle) > 1.0):
            if not self.allow_stretch:
                raise ValueError("walk program: the landing leg cannot reach its heel")
            cos_angle = np.clip(cos_angle, -1.0, 1.0)
        theta = delta - beta + np.arccos(cos_angle)
        theta = np.angle(np.exp(1j * theta))
        rb, rb_perp = rotate(theta, b), rotate(theta + np.pi / 2, b)
        slope = np.sum(d * rb_perp, axis=-1)
        thd = (md - np.sum(dd * rb, axis=-1)) / slope
        thdd = (
            mdd
            - np.sum(ddd * rb, axis=-1)
            - 2 * thd * np.sum(dd * rb_perp, axis=-1)
            + thd**2 * np.sum(d * rb, axis=-1)
        ) / slope
        return np.stack([theta, thd, thdd])

    def _stance_foot(
        self, t: np.ndarray, side: str, hip: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Foot angle (3, N) and ankle (3, N, 2) of ``side`` as if in stance (FO values in
        swing). In the heel rocker the angle follows from the hip (``hip``, or :meth:`hip`) and
        the stance knee program (:meth:`_heel_rocker`)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        stride, tau = self._since_ic(t, side)
        tau = np.minimum(tau, STANCE_FRACTION * self.stride_time_s)
        heel_x = self._heel_x(stride, side)
        angle = self._flat_or_forefoot(tau)
        early = tau < FOOT_FLAT_FRACTION * self.stride_time_s
        if np.any(early):
            hip = self.hip(t[early]) if hip is None else hip[:, early]
            heel = np.stack([heel_x[early], np.zeros(np.count_nonzero(early))], axis=-1)
            angle[:, early] = self._heel_rocker(hip, self.stance_knee(tau[early]), heel)
        return angle, self._ankle(t, side, angle)

    def _ankle(self, t: np.ndarray, side: str, angle: np.ndarray) -> np.ndarray:
        """Ankle (3, N, 2) of a stance foot at angle (3, N): it turns about the pivot, the heel's
        sole point until heel off, then the toe's (:meth:`pivot`)."""
        foot = self.model.foot
        late = self._since_ic(t, side)[1] > HEEL_OFF_FRACTION * self.stride_time_s
        local = np.where(late[:, None], foot.toe_sole_m, foot.heel_sole_m)
        th, thd, thdd = angle
        r, r_perp = rotate(th, local), rotate(th + np.pi / 2, local)
        return np.stack(
            [
                self.pivot(t, side) - r,
                -thd[:, None] * r_perp,
                -thdd[:, None] * r_perp + (thd**2)[:, None] * r,
            ]
        )

    def pivot(self, t: np.ndarray, side: str) -> np.ndarray:
        """The stance foot's ground contact point (N, 2): heel sole until heel off, then toe."""
        stride, tau = self._since_ic(t, side)
        foot = self.model.foot
        late = tau > HEEL_OFF_FRACTION * self.stride_time_s
        x = self._heel_x(stride, side) + np.where(
            late, foot.toe_sole_m[0] - foot.heel_sole_m[0], 0.0
        )
        return np.stack([x, np.zeros_like(x)], axis=-1)

    # ---- pelvis and HAT ----------------------------------------------------------------------

    def hip_x(self, t: np.ndarray) -> np.ndarray:
        """Horizontal mid-hip position (3, N) with its time derivatives."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = (len(self.hip_x_coef) - 1) // 2
        x = _fourier(t, self.step_omega, self.hip_x_coef[1 : 1 + n], self.hip_x_coef[1 + n :])
        x[0] += self.hip_x_coef[0] + self.speed_m_s * t
        x[1] += self.speed_m_s
        return x

    def _vault_height(self, t: np.ndarray, side: str) -> np.ndarray:
        """Hip height (3, N) over ``side``'s flat or rolling stance foot with its knee on the
        stance program (times from its foot flat to the contralateral IC)."""
        tau = self._since_ic(t, side)[1]
        ankle = self._ankle(t, side, self._flat_or_forefoot(tau))
        with np.errstate(invalid="ignore"):
            height = _leg_height(self.model, self.hip_x(t), ankle, self.stance_knee(tau))
        if not self.allow_stretch and not np.all(np.isfinite(height)):
            raise ValueError("walk program: the stance leg cannot reach under the hip")
        return height

    def hip(self, t: np.ndarray) -> np.ndarray:
        """Mid-hip position (3, N, 2) with its time derivatives.

        Its height follows from the leg that struck last, from its foot flat until
        :data:`BRIDGE_BEFORE_IC_FRACTION` before the contralateral IC: that leg's knee runs the
        stance program (:meth:`stance_knee`) and y = A_y + √(r(κ)² − (A_x − x)²)
        (:func:`_leg_height`). Around each IC (from that instant to the new leading foot's foot
        flat) a quintic bridges the two, C² at both ends.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        t_ff = FOOT_FLAT_FRACTION * self.stride_time_s
        before = BRIDGE_BEFORE_IC_FRACTION * self.stride_time_s
        half = self.stride_time_s / 2
        x = self.hip_x(t)
        y = np.zeros_like(x)
        since = {side: self._since_ic(t, side)[1] for side in SIDES}
        for side, other in (("r", "l"), ("l", "r")):
            leads = since[side] < since[other]
            vault = leads & (since[side] >= t_ff) & (since[side] < half - before)
            if np.any(vault):
                y[:, vault] = self._vault_height(t[vault], side)
            # Bridges after this side's IC, and before the other side's next IC.
            after = leads & (since[side] < t_ff)
            ahead = leads & (since[side] >= half - before)
            bridge = after | ahead
            if np.any(bridge):
                ic = np.where(ahead, t + half - since[side], t - since[side])[bridge]
                new = np.where(ahead[bridge], other, side)
                start, end = np.zeros((3, ic.size)), np.zeros((3, ic.size))
                for lead_side, trail_side in (("r", "l"), ("l", "r")):
                    sel = new == lead_side
                    if np.any(sel):
                        start[:, sel] = self._vault_height(ic[sel] - before, trail_side)
                        end[:, sel] = self._vault_height(ic[sel] + t_ff, lead_side)
                s_bridge = t[bridge] - (ic - before)
                y[:, bridge] = _quintic_bridge(start, end, before + t_ff, s_bridge)
        return np.stack([x, y], axis=-1)

    def stance_knee(self, tau: np.ndarray) -> np.ndarray:
        """Knee flexion (3, N) from IC to the contralateral IC (``tau`` since IC): a C² piecewise
        quintic (Hermite, :class:`~scipy.interpolate.BPoly`) through the states of
        :data:`STANCE_KNEE_PROGRAM`."""
        program = np.array(STANCE_KNEE_PROGRAM, dtype=float)
        knee = BPoly.from_derivatives(
            program[:, 0] * self.stride_time_s, np.deg2rad(program[:, 1:])
        )
        tau = np.asarray(tau, dtype=float)
        return np.stack([knee(tau), knee(tau, 1), knee(tau, 2)])

    def hat_angle(self, t: np.ndarray) -> np.ndarray:
        """θ_HAT (3, N): upright less :data:`HAT_LEAN_RAD`, oscillating at the step frequency."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = _fourier(t, self.step_omega, np.array([HAT_SWAY_RAD]), np.array([0.0]))
        out[0] += np.pi / 2 - HAT_LEAN_RAD
        return out

    # ---- the whole body ----------------------------------------------------------------------

    def _stance_leg(self, t: np.ndarray, side: str) -> np.ndarray:
        """Thigh, shank and foot angles (3, N, 3) with rates, for times in stance.

        Thigh and shank by two-link inverse kinematics from hip to ankle (knee in front).
        """
        m = self.model
        l1, l2 = m.length("thigh"), m.length("shank")
        hip = self.hip(t)
        angle, ankle = self._stance_foot(t, side, hip)
        d = ankle[0] - hip[0]
        r = np.hypot(d[:, 0], d[:, 1])
        if np.any(r >= l1 + l2):
            if not self.allow_stretch:
                raise ValueError("walk program stretches a leg beyond full extension")
            r = np.minimum(r, 0.9999 * (l1 + l2))
        cos_b = (l1**2 + r**2 - l2**2) / (2 * l1 * r)
        th1 = np.arctan2(d[:, 1], d[:, 0]) + np.arccos(cos_b)
        e = ankle[0] - hip[0] - l1 * direction(th1)
        th2 = np.arctan2(e[:, 1], e[:, 0])
        # Loop closure differentiated: [l1 u⊥(θ1), l2 u⊥(θ2)] θ̇ = Ȧ − Ṗ, and once more.
        jac = np.stack([l1 * direction(th1 + np.pi / 2), l2 * direction(th2 + np.pi / 2)], axis=-1)
        rates = np.linalg.solve(jac, (ankle[1] - hip[1])[..., None])[..., 0]
        centripetal = (
            l1 * direction(th1) * (rates[:, 0] ** 2)[:, None]
            + l2 * direction(th2) * (rates[:, 1] ** 2)[:, None]
        )
        accs = np.linalg.solve(jac, (ankle[2] - hip[2] + centripetal)[..., None])[..., 0]
        thigh = np.stack([th1, rates[:, 0], accs[:, 0]])
        shank = np.stack([th2, rates[:, 1], accs[:, 1]])
        return np.stack([thigh, shank, angle], axis=-1)

    def _leg(self, t: np.ndarray, side: str) -> np.ndarray:
        """Thigh, shank and foot angles (3, N, 3) with rates over the whole cycle.

        In swing the thigh angle, the knee flexion (θ_thigh − θ_shank) and the ankle angle
        (θ_foot − θ_shank) each run from their state at FO to their state at the next IC along a
        quintic spline through :data:`SWING_KNOTS` (:func:`_quintic_program`).
        """
        _, tau = self._since_ic(t, side)
        t_fo = STANCE_FRACTION * self.stride_time_s
        swing = tau > t_fo
        out = np.zeros((3, t.size, 3))
        if np.any(~swing):
            out[:, ~swing] = self._stance_leg(t[~swing], side)
        if np.any(swing):
            ends_t = (
                self.side_offset_s(side) + np.array([STANCE_FRACTION, 1.0]) * self.stride_time_s
            )
            thigh, shank, foot = np.moveaxis(self._stance_leg(ends_t, side), -1, 0)
            ic = {
                "thigh": thigh[0, 1],
                "knee": thigh[0, 1] - shank[0, 1],
                "ankle": foot[0, 1] - shank[0, 1],
            }
            ends = {"thigh": thigh, "knee": thigh - shank, "ankle": foot - shank}
            duration = self.stride_time_s - t_fo
            since_fo = tau[swing] - t_fo
            window = LIFT_AND_LANDING_FRACTION * self.stride_time_s
            angles = {}
            for name, pair in ends.items():
                knots = tuple((f, value(ic)) for f, value in SWING_KNOTS[name])
                # The spline joins the stance motion in position and rate; the accelerations
                # at FO and IC are taken up by short lift-off and landing terms.
                start, end = pair[:, 0].copy(), pair[:, 1].copy()
                start[2] = end[2] = 0.0
                angles[name] = (
                    _quintic_program(start, end, knots, duration, since_fo / duration)
                    + _acceleration_ramp(pair[2, 0], since_fo, window)
                    + _acceleration_ramp(pair[2, 1], duration - since_fo, window) * [[1], [-1], [1]]
                )
            shank = angles["thigh"] - angles["knee"]
            out[:, swing] = np.stack([angles["thigh"], shank, shank + angles["ankle"]], axis=-1)
        return out

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ (N, 9) at times t (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        l_hat = self.model.length("hat")
        hip = self.hip(t)
        hat = self.hat_angle(t)
        q = np.zeros((3, t.size, N_Q))
        q[:, :, ANGLE_INDEX["hat"]] = hat
        u, u_perp = direction(hat[0]), direction(hat[0] + np.pi / 2)
        head = hip.copy()
        head[0] += l_hat * u
        head[1] += l_hat * u_perp * hat[1][:, None]
        head[2] += l_hat * (u_perp * hat[2][:, None] - u * (hat[1] ** 2)[:, None])
        q[:, :, 0:2] = head
        for side in SIDES:
            thigh, shank, foot = np.moveaxis(self._leg(t, side), -1, 0)
            q[:, :, ANGLE_INDEX[f"{side}_thigh"]] = thigh
            q[:, :, ANGLE_INDEX[f"{side}_shank"]] = shank
            q[:, :, ANGLE_INDEX[f"{side}_foot"]] = foot
        return q[0], q[1], q[2]

    def whole_body_load(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Total ground force (N, 2) and its moment about the lab origin (N,) the motion needs.

        Rows 0–1 of M q̈ + h are Σ m_i (a_i − g) (whole-body Newton); the sum of the θ rows is the
        moment of the ground loads about the head top H, moved to the origin with + H × F.
        """
        m = self.model
        rhs = np.einsum("...ij,...j->...i", m.mass_matrix(q), qdd) + m.bias(q, qd)
        force = rhs[:, 0:2]
        moment = rhs[:, 2:].sum(axis=1) + q[:, 0] * force[:, 1] - q[:, 1] * force[:, 0]
        return force, moment

    def loads(
        self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Ground load per foot: force (N, 2) and moment about the lab origin (N,).

        Single support: the whole-body totals. Double support: the trailing foot's load is its
        value at the latest IC times the Ren et al. (2008) transitions, the leading foot takes
        the rest. Swing: zero.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        force, moment = self.whole_body_load(q, qd, qdd)
        stance = {side: self.in_stance(t, side) for side in SIDES}
        out = {
            side: (np.where(stance[side][:, None], force, 0.0), np.where(stance[side], moment, 0.0))
            for side in SIDES
        }
        both = stance["r"] & stance["l"]
        if not np.any(both):
            return out
        since = {s: self._since_ic(t[both], s)[1] for s in SIDES}
        right_leads = since["r"] < since["l"]
        s_ds = np.minimum(since["r"], since["l"])  # time since the latest IC
        t_ds = DOUBLE_SUPPORT_FRACTION * self.stride_time_s
        f0, m0 = self.whole_body_load(*self.evaluate(t[both] - s_ds))
        f_ap, f_v = transition_anterior(s_ds, t_ds), transition_vertical(s_ds, t_ds)
        trail_y = f0[:, 1] * f_v
        # f_ap falls linearly to zero at FO while f_v falls as exp(−(2t/T_ds)³): near FO the
        # anterior force is held inside the friction cone |F_x| ≤ μ F_y.
        limit = FRICTION_COEFFICIENT * trail_y
        trail_f = np.stack([np.clip(f0[:, 0] * f_ap, -limit, limit), trail_y], axis=-1)
        trail_m = m0 * f_v
        lead_f, lead_m = force[both] - trail_f, moment[both] - trail_m
        # The ground cannot pull: where the remainder would be a pull on the leading foot, the
        # trailing foot carries the whole load.
        pull = lead_f[:, 1] < 0
        trail_f[pull], trail_m[pull] = force[both][pull], moment[both][pull]
        lead_f[pull], lead_m[pull] = 0.0, 0.0
        for side, leads in (("r", right_leads), ("l", ~right_leads)):
            f, mo = out[side]
            f[both] = np.where(leads[:, None], lead_f, trail_f)
            mo[both] = np.where(leads, lead_m, trail_m)
        return out


# ---- solving the program --------------------------------------------------------------------

COP_START_M = 0.09  # single-support COP target: this far in front of the heel's sole point …
COP_END_BEFORE_TOE_M = 0.0  # … moving to this far behind the toe's sole point
N_HARMONICS = 12  # of the step frequency (≤ 22 Hz at 110 steps/min), horizontal hip motion


def cop_target(program: GaitProgram, t: np.ndarray) -> np.ndarray:
    """Target x (m) of the whole-body COP: heel → toe in single support, then to the next heel.

    In right single support (10–50 % of the cycle) it moves linearly from just in front of the
    right heel's sole point to just behind the toe's; in the following double support it moves
    smoothly (smootherstep) to the left heel's target; the left step repeats it half a stride on.
    """
    t_cycle = program.stride_time_s
    foot = program.model.foot
    toe = foot.toe_sole_m[0] - foot.heel_sole_m[0]
    start, end = COP_START_M, toe - COP_END_BEFORE_TOE_M
    phase = np.asarray(t, dtype=float) / t_cycle - DOUBLE_SUPPORT_FRACTION
    step = np.floor(phase / 0.5)
    w = (phase - 0.5 * step) / 0.5  # 0 at the start of a single support, 1 a step later
    single = 0.5 - DOUBLE_SUPPORT_FRACTION  # fraction of the cycle in one single support
    ss = w * 0.5 / single
    u = np.clip((w * 0.5 - single) / DOUBLE_SUPPORT_FRACTION, 0, 1)
    smooth = 10 * u**3 - 15 * u**4 + 6 * u**5
    half = program.stride_length_m / 2
    x = np.where(ss <= 1, start + ss * (end - start), end + smooth * (half + start - end))
    return x + step * half


def solve_program(
    model: PlanarModel,
    speed_m_s: float,
    stride_time_s: float,
    iterations: int = 15,
) -> GaitProgram:
    """The gait program whose horizontal hip motion puts the whole-body COP on :func:`cop_target`.

    The hip's mean offset and Fourier coefficients minimise the squared COP error over one step
    (200 instants) by Levenberg–Marquardt (Marquardt 1963) on a forward-difference Jacobian: the
    COP depends on the hip's horizontal motion directly (c ≈ x_COM − (h/g) ẍ_COM, the inverted
    pendulum) and through the hip height, which the stance legs make a function of it. The
    start is the inverted pendulum's answer to a hip moving at constant speed.
    """
    program = GaitProgram(
        model, speed_m_s, stride_time_s, np.zeros(1 + 2 * N_HARMONICS), allow_stretch=True
    )
    t = np.linspace(0.0, stride_time_s / 2, 200, endpoint=False)
    target = cop_target(program, t)
    program.hip_x_coef[0] = np.mean(target - speed_m_s * t)

    def cop_error(coef: np.ndarray) -> np.ndarray:
        program.hip_x_coef = coef
        force, moment = program.whole_body_load(*program.evaluate(t))
        return moment / force[:, 1] - target

    coef = program.hip_x_coef.copy()
    error = cop_error(coef)
    damping, h = 1e-3, 1e-6
    for _ in range(iterations):
        jac = np.stack([(cop_error(coef + h * e) - error) / h for e in np.eye(coef.size)], axis=-1)
        normal, gradient = jac.T @ jac, jac.T @ error
        while damping < 1e6:
            trial = coef - np.linalg.solve(normal + damping * np.diag(np.diag(normal)), gradient)
            trial_error = cop_error(trial)
            if trial_error @ trial_error < error @ error:
                gain = 1 - (trial_error @ trial_error) / (error @ error)
                coef, error, damping = trial, trial_error, damping / 3
                break
            damping *= 10
        if damping >= 1e6 or gain < 1e-4:
            break
    program.hip_x_coef = coef
    program.allow_stretch = False
    return program


# ---- the simulated walk -----------------------------------------------------------------------

COP_MIN_FORCE_N = 1.0  # the COP is left undefined (NaN) below this vertical force
JOINT_MOMENT_SIGN = {"hip": -1.0, "knee": 1.0, "ankle": -1.0}  # DESIGN §3 from model signs


@dataclass
class SimulatedWalk:
    """A walk of the planar model with exact kinematics, ground reactions and joint torques.

    Sagittal frame (x forward, y up, m); time from the first right IC. ``tau`` is in model
    signs (moments on the distal segment, CCW +, order hip_r, knee_r, ankle_r, hip_l, knee_l,
    ankle_l); ``joint_moments`` in DESIGN signs (hip extensor +, knee extensor +, ankle
    plantarflexor +) with DESIGN §4 column names; ``residual`` (T, 9) is what the nine
    equations of motion leave after the least-squares torques (zero up to rounding).
    """

    time_s: np.ndarray
    rate_hz: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    points: dict[str, np.ndarray]
    grf: dict[str, np.ndarray]
    cop: dict[str, np.ndarray]
    contact: dict[str, np.ndarray]
    tau: np.ndarray
    residual: np.ndarray
    joint_moments: dict[str, np.ndarray]
    joint_powers: dict[str, np.ndarray]
    clinical_angles: dict[str, np.ndarray]
    events: list[GaitEvent]
    model: PlanarModel
    program: GaitProgram
    subject: dict[str, Any]
    seed: int = 0


def _wrap_deg(angle_rad: np.ndarray) -> np.ndarray:
    """An angle in degrees wrapped to (−180°, 180°]."""
    return np.rad2deg(np.angle(np.exp(1j * angle_rad)))


def clinical_angles(q: np.ndarray) -> dict[str, np.ndarray]:
    """Hip and knee flexion, ankle dorsiflexion (deg) from absolute angles (METHODS §8.2)."""
    out = {}
    for side in SIDES:
        names = ("hat", f"{side}_thigh", f"{side}_shank", f"{side}_foot")
        hat, thigh, shank, foot = (q[:, ANGLE_INDEX[name]] for name in names)
        out[f"{side}_hip_flexion_deg"] = _wrap_deg(thigh - hat + np.pi)
        out[f"{side}_knee_flexion_deg"] = _wrap_deg(thigh - shank)
        out[f"{side}_ankle_dorsiflexion_deg"] = _wrap_deg(foot - shank - np.pi / 2)
    return out


def gait_events(program: GaitProgram, duration_s: float) -> list[GaitEvent]:
    """Foot strikes and foot offs of both sides within [0, duration_s], in time order."""
    events = []
    t_cycle = program.stride_time_s
    for side in SIDES:
        for kind, fraction in (("foot_strike", 0.0), ("foot_off", STANCE_FRACTION)):
            first = program.side_offset_s(side) + fraction * t_cycle
            k = np.arange(np.floor(-first / t_cycle), np.ceil((duration_s - first) / t_cycle) + 1)
            for time in first + k * t_cycle:
                if -1e-9 <= time <= duration_s + 1e-9:
                    events.append(GaitEvent(float(max(time, 0.0)), side, kind, "truth"))
    return sorted(events, key=lambda e: (e.time_s, e.side, e.kind))


def exact_dynamics(program: GaitProgram, t: np.ndarray) -> tuple:
    """q, q̇, q̈ (N, 9), ground loads per foot, τ (N, 6) and the residual (N, 9) at times t."""
    model = program.model
    q, qd, qdd = program.evaluate(t)
    loads = program.loads(t, q, qd, qdd)
    external = sum(model.foot_load(q, side, *loads[side]) for side in SIDES)
    tau, residual = model.inverse_dynamics(q, qd, qdd, external)
    return q, qd, qdd, loads, tau, residual


@lru_cache(maxsize=8)
def _program(
    mass_kg: float, height_m: float, speed_m_s: float, stride_time_s: float
) -> GaitProgram:
    return solve_program(PlanarModel.from_subject(mass_kg, height_m), speed_m_s, stride_time_s)


def simulate_walk(
    speed_m_s: float = 1.2,
    cadence_steps_min: float = 110.0,
    strides: int = 3,
    mass_kg: float = 75.0,
    height_m: float = 1.78,
    rate_hz: float = 1000.0,
    seed: int = 0,
) -> SimulatedWalk:
    """A level walk of ``strides`` right strides from the first right IC (t = 0).

    The walk is exact and noise-free; it depends only on its arguments (``seed`` is recorded
    for writers that add noise). Ground loads come from the whole-body equations (exact in
    single support, Ren et al. 2008 split in double support) and τ from the nine equations of
    motion by least squares (:meth:`PlanarModel.inverse_dynamics`).
    """
    if strides < 1 or rate_hz <= 0 or speed_m_s <= 0 or cadence_steps_min <= 0:
        raise ValueError("strides, rate, speed and cadence must be positive")
    stride_time = 120.0 / cadence_steps_min
    program = _program(float(mass_kg), float(height_m), float(speed_m_s), stride_time)
    model = program.model
    n = round(strides * stride_time * rate_hz) + 1
    t = np.arange(n) / rate_hz
    q, qd, qdd, loads, tau, residual = exact_dynamics(program, t)

    contact = {side: program.in_stance(t, side) for side in SIDES}
    grf, cop = {}, {}
    for side in SIDES:
        force, moment = loads[side]
        grf[side] = force
        defined = contact[side] & (force[:, 1] > COP_MIN_FORCE_N)
        x = np.full(n, np.nan)
        x[defined] = moment[defined] / force[defined, 1]
        cop[side] = np.stack([x, np.where(defined, 0.0, np.nan)], axis=-1)

    moments, powers = {}, {}
    for j, joint in enumerate(SIDE_JOINTS):
        side, name = joint.split("_")
        prox, dist = JOINT_SEGMENTS[joint]
        moments[f"{joint}_moment_Nm"] = JOINT_MOMENT_SIGN[name] * tau[:, j]
        omega = qd[:, ANGLE_INDEX[dist]] - qd[:, ANGLE_INDEX[prox]]
        powers[f"{joint}_power_W"] = tau[:, j] * omega

    subject = {
        "mass_kg": float(mass_kg),
        "height_m": float(height_m),
        "speed_m_s": float(speed_m_s),
        "cadence_steps_min": float(cadence_steps_min),
        "stride_time_s": stride_time,
        "stride_length_m": program.stride_length_m,
        "leg_length_m": model.length("thigh") + model.length("shank") + model.foot.ankle_height_m,
        "anthropometry": "winter",
    }
    return SimulatedWalk(
        time_s=t,
        rate_hz=float(rate_hz),
        q=q,
        qd=qd,
        qdd=qdd,
        points=model.points(q),
        grf=grf,
        cop=cop,
        contact=contact,
        tau=tau,
        residual=residual,
        joint_moments=moments,
        joint_powers=powers,
        clinical_angles=clinical_angles(q),
        events=gait_events(program, float(t[-1])),
        model=model,
        program=program,
        subject=subject,
        seed=int(seed),
    )
