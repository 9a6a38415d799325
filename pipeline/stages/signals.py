"""Low-pass differentiation: smoothed signals with their first and second time derivatives.

Differentiation amplifies noise in proportion to frequency (|jω| for velocity, ω² for
acceleration), so every route here is a low-pass differentiator: it follows the ideal response
jω (or −ω²) up to a cutoff and falls off above it (METHODS §4). The routes:

* ``butterworth``: zero-lag Butterworth (forward and backward pass) designed at f_c / C with the
  double-pass correction C = (2^(1/n_pass) − 1)^(1/(2N)) (Winter 2009), then central differences.
* ``usui_amidror``: the antisymmetric FIR low-pass differentiators of Usui & Amidror (1982),
  normalised to unit slope on a ramp (METHODS §4.1), applied twice for the second derivative.
* ``fir``: a windowed FIR low-pass differentiator: the ideal responses 1, jω and −ω² below ω_c
  (zero above), truncated to ±M samples and tapered by a window, each designed so that its −3 dB
  point relative to the ideal is the requested cutoff.
* ``savgol``: Savitzky–Golay local polynomial derivatives (Savitzky & Golay 1964), the window
  chosen so the first-derivative filter's −3 dB point is closest to the requested cutoff.
* ``basis``: SVD basis-function fit (see :mod:`pipeline.stages.basis`), Fourier harmonics up to the
* cutoff.

Every route works on a (T,) or (T, K) array with NaN gaps. Each run of finite samples of each
column is processed on its own, its edges padded by odd reflection (x(−k) = 2x(0) − x(k), which
keeps the value and the slope continuous), so a gap never spreads. Runs too short for the filter
are left NaN and reported in ``Derivatives.messages``.

The cutoff is a number from the configuration or, with ``cutoff_hz = "residual"``, Winter's
residual analysis (METHODS §4.4) on the whole signal group. Its noise line needs a white-noise
floor; data that were low-pass filtered before release (or hold no noise) have none, and then
Winter's criterion is taken at the largest white noise their spectrum allows (see
:func:`residual_analysis`), recorded as such in ``Derivatives.cutoff_source``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import optimize, signal

from ..config import SignalsSettings
from ..errors import ConfigError, TrialError
from ..model.contacts import true_runs
from ..model.jsonable import json_ready
from . import basis

METHODS = ("butterworth", "usui_amidror", "fir", "savgol", "basis")

#: Usui & Amidror (1982) Table I kernels as (offsets i, weights C_i), METHODS §4.1.
USUI_AMIDROR_KERNELS: dict[str, tuple[tuple[int, ...], tuple[float, ...]]] = {
    "central": ((1,), (1.0,)),
    "lanczos2": ((1, 2), (1.0, 2.0)),
    "lanczos3": ((1, 2, 3), (1.0, 2.0, 3.0)),
    "1f3": ((1, 2), (1.0, 1.0)),
    "2f3": ((1, 2, 3), (1.0, 1.0, 1.0)),
    "2f5": ((1, 2, 3, 4), (1.0, 1.0, 1.0, 1.0)),
    "3f3": ((2, 3, 4), (1.0, 1.0, 1.0)),
}

_HALF_POWER = 1.0 / math.sqrt(2.0)

#: Largest fall (dB) of the raw power spectral density across the residual analysis's noise band
#: that still counts as a white-noise floor. White noise gives 0 dB, with a scatter that shrinks
#: as the run grows; markers released smoothed (Vicon, OpenSim) fall far more (the figures are in
#: bench/figures.md). A tenfold fall of power
#: density across the band means it does not hold white noise. (A group with no power there at
#: all, e.g. all zeros, has no floor either.)
WHITE_FLOOR_MAX_DROP_DB = 10.0

#: The cutoff used when residual analysis is undefined (the group holds no power at all in the
#: noise band, e.g. an unused channel): 6 Hz, the walking marker cutoff of Winter (2009,
#: METHODS §4.5). ``[signals] fallback_cutoff_hz`` overrides it.
WALKING_CUTOFF_HZ = 6.0

#: ``cutoff_source`` of a cutoff that residual analysis chose at the noise line (white floor).
RESIDUAL_SOURCE = "residual"
#: ``cutoff_source`` of a cutoff that residual analysis chose at the spectral noise bound (no
#: white-noise floor, :func:`residual_analysis`).
NOISE_BOUND_SOURCE = "residual at the spectral noise bound (no white-noise floor)"


@dataclass(frozen=True)
class Derivatives:
    """A smoothed signal ``x`` and its derivatives ``dx`` (units/s) and ``ddx`` (units/s²).

    ``cutoff_hz`` is the cutoff asked for (from the configuration or the residual analysis, see
    ``cutoff_source``). ``band_hz`` gives, for x, dx and ddx, the −3 dB point of the filter that
    produced it, relative to the ideal response 1, jω, −ω² (None for the basis route, which is not
    a time-invariant filter). ``params`` holds the design details (kernel, window, order…);
    ``messages`` the runs that were too short and the residual analysis's remarks, one line
    each; ``residual_analysis`` the analysis when it chose the cutoff.
    """

    x: np.ndarray
    dx: np.ndarray
    ddx: np.ndarray
    rate_hz: float
    method: str
    cutoff_hz: float
    cutoff_source: str
    band_hz: tuple[float, float, float] | None
    params: dict[str, Any] = field(default_factory=dict)
    messages: tuple[str, ...] = ()
    residual_analysis: ResidualAnalysis | None = None

    def summary(self) -> dict[str, Any]:
        """The filter choices as ``summary.json`` records them (plain JSON types)."""
        return {
            "method": self.method,
            "cutoff_hz": self.cutoff_hz,
            "cutoff_source": self.cutoff_source,
            "band_hz": None if self.band_hz is None else [float(b) for b in self.band_hz],
            "params": {k: json_ready(v) for k, v in self.params.items()},
            "residual_analysis": (
                None if self.residual_analysis is None else self.residual_analysis.summary()
            ),
            "messages": list(self.messages),
        }


# ---------------------------------------------------------------------------------------------
# Frequency responses and −3 dB points


def butterworth_correction(order: int, n_pass: int = 2) -> float:
    """C = (2^(1/n_pass) − 1)^(1/(2N)): design at f_c / C so n_pass passes are −3 dB at f_c.

    N = 2, two passes: C = 0.802 (Winter 2009, METHODS §4.2).
    """
    return (2.0 ** (1.0 / n_pass) - 1.0) ** (1.0 / (2.0 * order))


def _half_power_point(relative_gain: Callable[[np.ndarray], np.ndarray], rate_hz: float) -> float:
    """The lowest frequency (Hz) where |gain relative to ideal| falls to 1/√2.

    ``relative_gain`` takes ω in rad/sample (0 < ω ≤ π).
    """
    omega = np.linspace(1e-4, np.pi, 4001)
    below = np.nonzero(np.abs(relative_gain(omega)) < _HALF_POWER)[0]
    if below.size == 0:
        return rate_hz / 2.0
    j = below[0]
    root = optimize.brentq(
        lambda w: abs(float(relative_gain(np.array([w]))[0])) - _HALF_POWER, omega[j - 1], omega[j]
    )
    return root * rate_hz / (2.0 * np.pi)


def _kernel_gain(weights: np.ndarray, deriv: int) -> Callable[[np.ndarray], np.ndarray]:
    """Gain of the correlation kernel y(k) = Σₙ w[n] x(k+n), n = −M…M, relative to (jω)^deriv.

    For a symmetric (deriv 0, 2) or antisymmetric (deriv 1) kernel the ratio is real.
    """
    half = (len(weights) - 1) // 2
    n = np.arange(-half, half + 1)

    def gain(omega: np.ndarray) -> np.ndarray:
        response = np.exp(1j * np.outer(omega, n)) @ weights
        return np.real(response / (1j * omega) ** deriv)

    return gain


def _central_difference_gain(deriv: int) -> Callable[[np.ndarray], np.ndarray]:
    """Central differences relative to jω and −ω²: sin ω / ω and (sin(ω/2) / (ω/2))²."""
    if deriv == 0:
        return lambda omega: np.ones_like(omega)
    if deriv == 1:
        return lambda omega: np.sin(omega) / omega
    return lambda omega: (np.sin(omega / 2.0) / (omega / 2.0)) ** 2


@functools.lru_cache(maxsize=64)
def butterworth_band(rate_hz: float, cutoff_hz: float, order: int) -> tuple[float, float, float]:
    """−3 dB points of x, dx, ddx for the double-pass Butterworth + central differences.

    Winter's C is exact for the analog response; after the bilinear transform the digital
    double pass is −3 dB slightly off the request (6.04 Hz for 6 Hz at 100 Hz), stated here.
    """
    design_hz = cutoff_hz / butterworth_correction(order)
    omega_d = 2.0 * np.pi * design_hz / rate_hz

    def two_pass(w: np.ndarray) -> np.ndarray:
        """|H|² of one pass of the bilinear-transform Butterworth: the gain of both passes."""
        return 1.0 / (1.0 + (np.tan(w / 2.0) / np.tan(omega_d / 2.0)) ** (2 * order))

    return tuple(  # type: ignore[return-value]
        _half_power_point(lambda w, d=d: two_pass(w) * _central_difference_gain(d)(w), rate_hz)
        for d in range(3)
    )


# ---------------------------------------------------------------------------------------------
# Runs of valid samples


def _odd_reflect(run: np.ndarray, pad: int) -> np.ndarray:
    """Pad along axis 0 by point reflection about each end sample, x(−k) = 2x(0) − x(k)
    (pad ≤ len − 1)."""
    widths = [(pad, pad)] + [(0, 0)] * (run.ndim - 1)
    return np.pad(run, widths, mode="reflect", reflect_type="odd")


def _curvature_keeping_reflect(run: np.ndarray, pad: int, fit: int) -> np.ndarray:
    """Pad along axis 0 so that value, slope and curvature run on across each end: a cubic p
    fitted by least squares to the ``fit`` end samples is continued beyond the end, and the
    residual r = x − p about it is point-reflected, x(−k) = p(−k) + 2r(0) − r(k).

    Plain odd reflection flips the curvature at the end sample, which pulls the second
    derivative there towards zero (the end-point error of Vint & Hinrichs 1996; extrapolated
    padding points: Smith 1989). A cubic rather than a quadratic, so that the k² term estimates
    the curvature at the end and not its average over the window (a quadratic's would take up
    the k³ term); any cubic is continued exactly. Odd reflection is the case p = 0, used for
    runs shorter than four samples (pad ≤ len − 1)."""
    n = run.shape[0]
    fit = min(n, fit)
    if fit < 4:
        return _odd_reflect(run, pad)
    k = np.arange(-pad, max(pad, fit) + 1, dtype=float)
    design = np.vander(k, 4, increasing=True)  # 1, k, k², k³

    def before(x: np.ndarray) -> np.ndarray:
        flat = x.reshape(n, -1)
        coef = np.linalg.lstsq(design[pad : pad + fit], flat[:fit], rcond=None)[0]
        p = design @ coef  # rows k = −pad … max(pad, fit)
        r = flat[: pad + 1] - p[pad : 2 * pad + 1]  # r(0) … r(pad)
        head = p[:pad] + 2.0 * r[0] - r[pad:0:-1]  # k = −pad … −1
        return head.reshape((pad, *x.shape[1:]))

    return np.concatenate([before(run), run, before(run[::-1])[::-1]], axis=0)


#: Filters the runs (n, k) of k columns along axis 0 into x, dx, ddx of the same shape.
RunFilter = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def signal_label(col: int, names: Sequence[str] | None) -> str:
    """How a message names column ``col`` of a group: by its signal's name when the caller gave
    the group's ``names`` (one per column, in the user's terms), else by its index."""
    return f"column {col}" if names is None else names[col]


def _by_runs(
    x: np.ndarray,
    min_length: int,
    run_filter: RunFilter,
    what: str,
    names: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Apply ``run_filter`` to every run of finite samples of every column of ``x``; the columns
    that share a run are filtered together. Messages name a column by :func:`signal_label`."""
    flat = x.reshape(x.shape[0], -1)
    outs = [np.full(flat.shape, np.nan) for _ in range(3)]
    messages = []
    spans: dict[tuple[int, int], list[int]] = {}
    for col in range(flat.shape[1]):
        for first, last in true_runs(np.isfinite(flat[:, col])):
            start, stop = int(first), int(last) + 1
            if stop - start < min_length:
                multiple = flat.shape[1] > 1 or names is not None
                where = f"{signal_label(col, names)}, " if multiple else ""
                messages.append(
                    f"{where}samples {start}–{stop - 1}: run of {stop - start} samples is shorter "
                    f"than the {min_length} that {what} needs; left empty"
                )
                continue
            spans.setdefault((start, stop), []).append(col)
    for (start, stop), cols in spans.items():
        for out, part in zip(outs, run_filter(flat[start:stop][:, cols]), strict=True):
            out[start:stop, cols] = part
    return (*(out.reshape(x.shape) for out in outs), messages)


def _kernel_filter(kernels: Sequence[np.ndarray], rate_hz: float) -> RunFilter:
    """A run filter from three correlation kernels (per-sample units) for x, dx, ddx."""
    half = max((len(k) - 1) // 2 for k in kernels)
    full = [np.pad(k, half - (len(k) - 1) // 2) for k in kernels]

    def run_filter(run: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        padded = _curvature_keeping_reflect(run, half, max(4, half + 1))
        return tuple(  # type: ignore[return-value]
            np.column_stack([np.correlate(column, k, mode="valid") for column in padded.T])
            * rate_hz**d
            for d, k in enumerate(full)
        )

    return run_filter


def _kernel_length(kernels: Sequence[np.ndarray]) -> int:
    return max(len(k) for k in kernels)


def _kernel_bands(kernels: Sequence[np.ndarray], rate_hz: float) -> tuple[float, float, float]:
    return tuple(_half_power_point(_kernel_gain(k, d), rate_hz) for d, k in enumerate(kernels))  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# The differentiators


def _check_rate_and_cutoff(
    rate_hz: float, cutoff_hz: float, nyquist_factor: float, method: str
) -> None:
    if not rate_hz > 0:
        raise ConfigError(f"sampling rate must be positive, got {rate_hz} Hz")
    nyquist = rate_hz / 2.0
    if not cutoff_hz > 0:
        raise ConfigError(f"[signals] cutoff_hz must be positive, got {cutoff_hz}")
    if cutoff_hz / nyquist_factor >= nyquist:
        extra = (
            f" (design frequency {cutoff_hz / nyquist_factor:.3g} Hz after the double-pass "
            "correction)"
            if nyquist_factor != 1
            else ""
        )
        raise ConfigError(
            f"[signals] cutoff {cutoff_hz:g} Hz for {method} is at or above the Nyquist frequency "
            f"{nyquist:g} Hz of data sampled at {rate_hz:g} Hz{extra}"
        )


@functools.lru_cache(maxsize=64)
def butter_coefficients(order: int, wn: float) -> tuple[np.ndarray, np.ndarray]:
    """Transfer function (b, a) of the digital Butterworth low-pass of ``order`` at ``wn``
    (a fraction of the Nyquist frequency): ``scipy.signal.butter(order, wn)``, designed once
    per (order, wn) in a process (the plates and the events ask for the same few designs for
    every trial). The arrays are shared between callers: not to be modified."""
    return signal.butter(order, wn)


#: What a zero-lag Butterworth's ``cutoff_hz`` means (:func:`lowpass`, :func:`design_hz`).
CUTOFF_CONVENTIONS = ("corrected", "uncorrected")


def design_hz(cutoff_hz: float, order: int, convention: str) -> float:
    """The frequency a zero-lag (forward and backward) Butterworth of ``order`` is designed at.

    ``convention`` says what ``cutoff_hz`` is:

    * ``"corrected"``: the −3 dB point of both passes together. The design is at f_c / C,
      C = (2^(1/2) − 1)^(1/(2N)) (:func:`butterworth_correction`; Winter 2009, METHODS §4.2).
      The kinematics' differentiator (:func:`butterworth`) uses it: the recorded cutoff is the
      one the filtered signal has.
    * ``"uncorrected"``: the −3 dB point of one pass (the design frequency itself), so the two
      passes are −6 dB at f_c and act as a filter of order 2N. The force-plate loads
      (``[forceplates] lowpass_hz``) and the trajectories the events are found on use it, as a
      lab's software states a plate filter.
    """
    if convention == "corrected":
        return cutoff_hz / butterworth_correction(order)
    if convention == "uncorrected":
        return cutoff_hz
    raise ValueError(f"cutoff convention must be one of {CUTOFF_CONVENTIONS}, not {convention!r}")


def lowpass(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    order: int = 2,
    *,
    convention: str,
    axis: int = 0,
) -> np.ndarray:
    """Zero-lag Butterworth low-pass of ``x`` along ``axis``: ``order`` forward, then backward
    (``scipy.signal.filtfilt``, its odd extension at both ends), at ``cutoff_hz`` read by
    ``convention`` (:func:`design_hz`; ``"corrected"`` or ``"uncorrected"``). ``rate_hz`` is the
    sampling rate. The signal must be longer than 3 (2 ``order`` + 1) samples and finite."""
    b, a = butter_coefficients(order, design_hz(cutoff_hz, order, convention) / (0.5 * rate_hz))
    return signal.filtfilt(b, a, x, axis=axis)


@functools.lru_cache(maxsize=64)
def _butterworth_sos(order: int, design_hz: float, rate_hz: float) -> np.ndarray:
    """``scipy.signal.butter(order, design_hz, fs=rate_hz, output="sos")``, designed once per
    trial's cutoff (the landmarks, the segment angles and q share it); not to be modified."""
    return signal.butter(order, design_hz, fs=rate_hz, output="sos")


def butterworth(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    order: int = 2,
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Zero-lag Butterworth low-pass at ``cutoff_hz`` (−3 dB of both passes: the ``"corrected"``
    convention of :func:`design_hz`), then central differences v = (x₊ − x₋)/(2T),
    a = (x₊ − 2x + x₋)/T² (Winter 2009; METHODS §4.2). Second-order sections on each run of
    finite samples padded to keep its end curvature (:func:`_curvature_keeping_reflect`)."""
    correction = butterworth_correction(order)
    _check_rate_and_cutoff(rate_hz, cutoff_hz, correction, "butterworth")
    sos = _butterworth_sos(order, design_hz(cutoff_hz, order, "corrected"), rate_hz)
    # transients of the filter die out within a few periods of the cutoff
    settle = math.ceil(3.0 * rate_hz / cutoff_hz)

    def run_filter(run: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = run.shape[0]
        pad = min(settle, n - 1)
        fit = max(4, math.ceil(rate_hz / cutoff_hz))  # one period of the cutoff
        padded = _curvature_keeping_reflect(run, pad, fit)
        smooth = signal.sosfiltfilt(sos, padded, axis=0, padtype=None)
        velocity = (smooth[2:] - smooth[:-2]) * (rate_hz / 2.0)
        acceleration = (smooth[2:] - 2.0 * smooth[1:-1] + smooth[:-2]) * rate_hz**2
        inner = slice(pad - 1, pad - 1 + n)
        return smooth[pad : pad + n], velocity[inner], acceleration[inner]

    min_length = max(3, math.ceil(rate_hz / cutoff_hz))
    xs, dx, ddx, messages = _by_runs(x, min_length, run_filter, f"a {cutoff_hz:g} Hz filter", names)
    return Derivatives(
        xs,
        dx,
        ddx,
        rate_hz,
        "butterworth",
        cutoff_hz,
        "config",
        butterworth_band(rate_hz, cutoff_hz, order),
        {"order": order, "design_hz": cutoff_hz / correction, "correction": correction},
        tuple(messages),
    )


def usui_amidror_kernels(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Correlation kernels (per-sample units) of a Usui & Amidror (1982) differentiator.

    dx: y(k) = Σ C_i (x(k+i) − x(k−i)) / (2 Σ i C_i), unit slope on a ramp (METHODS §4.1).
    ddx: the differentiator applied twice.
    x: the differentiator applied to the trapezoidal running integral of x **[derived]**, a
    symmetric low-pass of unit DC gain whose response is the differentiator's relative response
    times (ω/2)·cot(ω/2), i.e. the same low-pass shape within a few per cent below 0.1·f_s.
    """
    if name not in USUI_AMIDROR_KERNELS:
        raise ConfigError(
            f"[signals] unknown Usui–Amidror kernel {name!r}; one of {sorted(USUI_AMIDROR_KERNELS)}"
        )
    offsets, weights = USUI_AMIDROR_KERNELS[name]
    half = max(offsets)
    norm = 2.0 * sum(i * c for i, c in zip(offsets, weights, strict=True))
    d1 = np.zeros(2 * half + 1)
    smooth = np.zeros(2 * half + 1)
    for i, c in zip(offsets, weights, strict=True):
        d1[half + i] += c / norm
        d1[half - i] -= c / norm
        # trapezoid integral from k−i to k+i: ½x(k−i) + x(k−i+1) + … + x(k+i−1) + ½x(k+i)
        smooth[half - i + 1 : half + i] += c / norm
        smooth[[half - i, half + i]] += 0.5 * c / norm
    return smooth, d1, np.convolve(d1, d1)


@functools.lru_cache(maxsize=64)
def nearest_kernel_name(rate_hz: float, cutoff_hz: float) -> str:
    """The Table I kernel whose first-derivative −3 dB point is closest to ``cutoff_hz``."""
    bands = {
        name: _half_power_point(_kernel_gain(usui_amidror_kernels(name)[1], 1), rate_hz)
        for name in USUI_AMIDROR_KERNELS
    }
    return min(bands, key=lambda name: abs(bands[name] - cutoff_hz))


def usui_amidror(
    x: np.ndarray, rate_hz: float, kernel: str = "2f3", names: Sequence[str] | None = None
) -> Derivatives:
    """Usui & Amidror (1982) low-pass differentiation with a Table I kernel (METHODS §4.1)."""
    kernels = usui_amidror_kernels(kernel)
    bands = _kernel_bands(kernels, rate_hz)
    xs, dx, ddx, messages = _by_runs(
        x,
        _kernel_length(kernels),
        _kernel_filter(kernels, rate_hz),
        f"the {kernel} kernel",
        names,
    )
    return Derivatives(
        xs,
        dx,
        ddx,
        rate_hz,
        "usui_amidror",
        bands[1],
        "kernel",
        bands,
        {"kernel": kernel},
        tuple(messages),
    )


def _ideal_lowpass_kernel(omega_c: float, half: int, deriv: int, window: np.ndarray) -> np.ndarray:
    """Windowed impulse response of the ideal response (jω)^deriv, deriv 0 or 1, for |ω| < ω_c.

    Correlation weights (per-sample units) w[n] = h[−n] of h[n] = (1/2π) ∫ (jω)^d e^{jωn} dω:
    d = 0: sin(ω_c n)/(πn); d = 1: (ω_c n cos ω_c n − sin ω_c n)/(πn²) (METHODS §4.1), so
    w = −h. Truncation and taper break the conditions the ideal responses meet at ω → 0; they
    are restored so that constants and ramps pass exactly: Σw = 1 (d = 0), Σn·w = 1 (d = 1).
    """
    n = np.arange(-half, half + 1, dtype=float)
    m = np.where(n == 0, 1.0, n)
    s, c = np.sin(omega_c * m), np.cos(omega_c * m)
    if deriv == 0:
        h = np.where(n == 0, omega_c / np.pi, s / (np.pi * m)) * window
        return h / np.sum(h)
    h = np.where(n == 0, 0.0, (s - omega_c * m * c) / (np.pi * m**2)) * window
    return h / np.sum(n * h)


def _design_edge(
    gain_at_target: Callable[[float], float], level: float, omega_target: float
) -> float:
    """The lowest ideal band edge ω_c whose windowed kernel has gain ``level`` at the target."""
    grid = np.linspace(0.5 * omega_target, np.pi, 400)
    above = np.nonzero([gain_at_target(w) >= level for w in grid])[0]
    if above.size == 0 or above[0] == 0:
        raise ValueError("no band edge reaches the requested gain")
    j = above[0]
    return optimize.brentq(lambda w: gain_at_target(w) - level, grid[j - 1], grid[j])


@functools.lru_cache(maxsize=64)
def _fir_band_edge(
    target: float, deriv: int, half_width: int, level: float, window: str | tuple
) -> float:
    """The ideal band edge ω_c (rad/sample) giving the windowed kernel ``level`` at ``target``."""
    taper = signal.get_window(window, 2 * half_width + 1, fftbins=False)

    def gain(omega_c: float) -> float:
        kernel = _ideal_lowpass_kernel(omega_c, half_width, deriv, taper)
        return float(_kernel_gain(kernel, deriv)(np.array([target]))[0])

    return _design_edge(gain, level, target)


def fir_kernels(
    rate_hz: float, cutoff_hz: float, periods: float = 2.0, window: str | tuple = "hamming"
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Windowed-FIR low-pass (d = 0), differentiator (d = 1) and second differentiator (d = 2).

    The low-pass and the differentiator have half-length M = ⌈periods · f_s / f_c⌉ samples and
    their ideal band edge ω_c solved so that the gain relative to 1 or jω is 1/√2 at
    ``cutoff_hz``. The second differentiator is a differentiator of half-length ⌈M/2⌉ applied
    twice, each designed for gain 2^(−1/4) at the cutoff, so the cascade is −3 dB there relative
    to −ω², keeps 2M + 1 taps and is exact on parabolas (a single truncated −ω² kernel is not:
    its second moment is dominated by its tails).
    """
    _check_rate_and_cutoff(rate_hz, cutoff_hz, 1.0, "fir")
    window = tuple(window) if isinstance(window, list) else window  # ["kaiser", 8.6] from TOML
    half = math.ceil(periods * rate_hz / cutoff_hz)
    target = 2.0 * np.pi * cutoff_hz / rate_hz
    parts = [(0, half, _HALF_POWER), (1, half, _HALF_POWER), (1, math.ceil(half / 2), 2**-0.25)]
    kernels, edges = [], []
    for deriv, half_width, level in parts:
        try:
            omega_c = _fir_band_edge(target, deriv, half_width, level, window)
        except ValueError:
            raise ConfigError(
                f"[signals] fir cutoff {cutoff_hz:g} Hz cannot be reached with a "
                f"{2 * half_width + 1}-tap filter at {rate_hz:g} Hz; lower the cutoff"
            ) from None
        taper = signal.get_window(window, 2 * half_width + 1, fftbins=False)
        kernels.append(_ideal_lowpass_kernel(omega_c, half_width, deriv, taper))
        edges.append(omega_c * rate_hz / (2.0 * np.pi))
    smooth, first, factor = kernels
    params = {"half_width": half, "window": window, "design_edges_hz": edges}
    return [smooth, first, np.convolve(factor, factor)], params


def fir(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    periods: float = 2.0,
    window: str = "hamming",
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Windowed-FIR low-pass differentiation designed for ``cutoff_hz`` (METHODS §4.1)."""
    kernels, params = fir_kernels(rate_hz, cutoff_hz, periods, window)
    xs, dx, ddx, messages = _by_runs(
        x,
        _kernel_length(kernels),
        _kernel_filter(kernels, rate_hz),
        f"a {len(kernels[0])}-tap FIR filter",
        names,
    )
    return Derivatives(
        xs,
        dx,
        ddx,
        rate_hz,
        "fir",
        cutoff_hz,
        "config",
        _kernel_bands(kernels, rate_hz),
        params,
        tuple(messages),
    )


def savgol_kernels(window_length: int, polyorder: int) -> list[np.ndarray]:
    """Savitzky–Golay correlation kernels for d = 0, 1, 2 (scipy.signal.savgol_coeffs, 'dot')."""
    return [signal.savgol_coeffs(window_length, polyorder, deriv=d, use="dot") for d in range(3)]


@functools.lru_cache(maxsize=64)
def savgol_window(rate_hz: float, cutoff_hz: float, polyorder: int) -> int:
    """The odd window length whose first-derivative −3 dB point is closest to ``cutoff_hz``."""
    _check_rate_and_cutoff(rate_hz, cutoff_hz, 1.0, "savgol")
    first = polyorder + 2 if polyorder % 2 else polyorder + 3
    candidates = range(first, max(first, 4 * math.ceil(rate_hz / cutoff_hz)) + 3, 2)
    errors = {
        w: abs(
            _half_power_point(_kernel_gain(savgol_kernels(w, polyorder)[1], 1), rate_hz) - cutoff_hz
        )
        for w in candidates
    }
    return min(errors, key=errors.__getitem__)


def savgol(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    polyorder: int = 3,
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Savitzky–Golay smoothing and derivatives (METHODS §4.3), window chosen for ``cutoff_hz``."""
    if polyorder < 2:
        raise ConfigError("[signals] savgol_polyorder must be at least 2 for second derivatives")
    window = savgol_window(rate_hz, cutoff_hz, polyorder)
    kernels = savgol_kernels(window, polyorder)
    xs, dx, ddx, messages = _by_runs(
        x,
        window,
        _kernel_filter(kernels, rate_hz),
        f"a {window}-point Savitzky–Golay window",
        names,
    )
    return Derivatives(
        xs,
        dx,
        ddx,
        rate_hz,
        "savgol",
        cutoff_hz,
        "config",
        _kernel_bands(kernels, rate_hz),
        {"window_length": window, "polyorder": polyorder},
        tuple(messages),
    )


def basis_route(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    cycles: Sequence[tuple[float, float]] | None = None,
    start_time_s: float = 0.0,
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Basis-function fit per cycle (or over the whole record) with analytic derivatives
    (:mod:`pipeline.stages.basis`): constant, trend and the Fourier harmonics k/period ≤ cutoff.

    A gait cycle is nearly periodic, and the trend takes up the difference between its ends. A
    whole record is not, so its fit adds Legendre P₂ and P₃ for the smooth non-periodic part,
    which a Fourier series alone fits with Gibbs ringing at the ends. (Per cycle they would
    only make the fit ill-conditioned.)

    Samples outside every cycle, and samples that were NaN, stay NaN.
    """
    _check_rate_and_cutoff(rate_hz, cutoff_hz, 1.0, "basis")
    t = start_time_s + np.arange(x.shape[0]) / rate_hz
    windows = list(cycles) if cycles is not None else [(float(t[0]), float(t[-1]))]
    flat = x.reshape(x.shape[0], -1)
    outs = [np.full(flat.shape, np.nan) for _ in range(3)]
    polynomial = 3 if cycles is None else 0
    harmonics, messages = [], []
    free = np.ones(x.shape[0], dtype=bool)  # the first window containing a sample wins
    for start, end in windows:
        spec = basis.BasisSpec(
            harmonics=math.floor(cutoff_hz * (end - start)), legendre_degree=polynomial
        )
        harmonics.append(spec.harmonics)
        terms = spec.terms(start, end)
        window = (t >= start) & (t <= end)  # the fit uses every sample of the window
        design = basis.design_matrix(terms, t[window])
        block = flat[window]
        complete = np.isfinite(block).all(axis=0)
        coef = np.full((len(terms), flat.shape[1]), np.nan)
        if complete.any():  # columns without gaps share one solve
            coef[:, complete] = basis.least_squares(design, block[:, complete])[0]
        for col in np.nonzero(~complete)[0]:
            if np.isfinite(block[:, col]).sum() < len(terms):
                messages.append(
                    f"{signal_label(col, names)}, window {start:.3f}–{end:.3f} s: fewer finite "
                    "samples than "
                    f"the {len(terms)} basis terms; left empty"
                )
                continue
            coef[:, col] = basis.fit_basis(t[window], block[:, col], terms).coefficients
        owned = window & free  # a sample shared by two windows is evaluated by the first
        free &= ~window
        for d, out in enumerate(outs):
            values = basis.design_matrix(terms, t[owned], d) @ coef
            out[owned] = np.where(np.isfinite(flat[owned]), values, np.nan)
    return Derivatives(
        *(out.reshape(x.shape) for out in outs),
        rate_hz,
        "basis",
        cutoff_hz,
        "config",
        None,
        {"windows_s": windows, "harmonics": harmonics},
        tuple(messages),
    )


# ---------------------------------------------------------------------------------------------
# Residual analysis (Winter)


@dataclass(frozen=True)
class ResidualAnalysis:
    """Winter's residual analysis of a signal group (METHODS §4.4).

    ``residual`` is R(f_c) per candidate cutoff and column (RMS of raw − filtered over the finite
    samples; NaN for the candidates no crossing needed, see :func:`residual_analysis`). The line
    fitted to each column's R(f) over ``fit_band_hz`` has intercept ``noise_rms`` at f = 0.
    Each column's cutoff is where R first falls to its ``noise_level_rms``; the group's
    ``crossing_hz`` is the median of the column cutoffs (robust to one odd column; every column
    of a group is filtered with it).

    The noise line assumes that the fit band holds white noise only. ``noise_band_drop_db``
    tests that on the raw data: the fall of the power spectral density from the lower to the
    upper half of the fit band (about 0 dB for white noise). With a white-noise floor (median
    fall at most :data:`WHITE_FLOOR_MAX_DROP_DB`) the level is the line's intercept, Winter's
    estimate of the noise, and ``source`` is :data:`RESIDUAL_SOURCE`. Without one (the data were
    low-pass filtered before they reached us, or hold no noise) the line extrapolates that
    earlier filter's tail instead of noise, and the level is ``noise_bound_rms``, the largest
    white noise the spectrum allows, or the values' storage rounding where that is larger
    (:func:`residual_analysis`); ``source`` is then :data:`NOISE_BOUND_SOURCE`. Only a group
    with no power at all in the band has ``cutoff_hz`` at the stated fallback (``source`` says
    so).
    """

    frequencies_hz: np.ndarray
    residual: np.ndarray  # (F, K)
    noise_rms: np.ndarray  # (K,)
    noise_bound_rms: np.ndarray  # (K,)
    noise_level_rms: np.ndarray  # (K,)
    column_cutoffs_hz: np.ndarray  # (K,)
    crossing_hz: float
    cutoff_hz: float
    source: str
    fit_band_hz: tuple[float, float]
    order: int
    noise_band_drop_db: np.ndarray  # (K,)
    messages: tuple[str, ...] = ()

    def summary(self) -> dict[str, Any]:
        """What ``summary.json`` records."""
        return {
            "method": "residual analysis (Winter 2009)",
            "cutoff_hz": self.cutoff_hz,
            "source": self.source,
            "crossing_hz": self.crossing_hz,
            "column_cutoffs_hz": [float(c) for c in self.column_cutoffs_hz],
            "noise_level_rms": [float(v) for v in self.noise_level_rms],
            "fit_band_hz": list(self.fit_band_hz),
            "order": self.order,
            "noise_band_drop_db": [float(d) for d in self.noise_band_drop_db],
            "messages": list(self.messages),
        }


def butterworth_sos_bank(order: int, design_hz: np.ndarray, rate_hz: float) -> np.ndarray:
    """Second-order sections (F, S, 6) of digital Butterworth low-passes at each ``design_hz``.

    The analog prototype's poles p_m = −exp(iπm/(2N)), m = −N+1, −N+3, …, N−1 (Butterworth
    1930), mapped by the bilinear transform with prewarping, z = (1 + Kp)/(1 − Kp),
    K = tan(π f_d / f_s); all N zeros at z = −1; the gain sets unit DC gain and sits in the
    first section. Conjugate pole pairs make the sections, the pair nearest the unit circle
    last; with N odd the real pole comes first and the last section keeps a single zero. This
    is the design of ``scipy.signal.butter(order, f_d, fs=f_s, output="sos")`` (whose pairing of
    zeros may differ for odd N near Nyquist: the same cascade up to rounding), computed for all
    candidates at once.
    """
    design_hz = np.asarray(design_hz, dtype=float)
    k = np.tan(np.pi * design_hz / rate_hz)[:, None]
    m = np.arange(-order + 1, 0, 2)  # one pole of each conjugate pair, nearest the axis first
    prototype = -np.exp(1j * np.pi * m / (2 * order))
    z = (1.0 + k * prototype) / (1.0 - k * prototype)  # (F, pairs)
    poles = [z[:, pair] for pair in range(z.shape[1] - 1, -1, -1)]  # farthest from |z| = 1 first
    if order % 2:  # the real pole p = −1
        poles.insert(0, (1.0 - k[:, 0]) / (1.0 + k[:, 0]))
    sos = np.zeros((design_hz.size, len(poles), 6))
    sos[:, :, :4] = [1.0, 2.0, 1.0, 1.0]
    for section, pole in enumerate(poles):
        sos[:, section, 4] = -2.0 * pole.real if np.iscomplexobj(pole) else -pole
        sos[:, section, 5] = np.abs(pole) ** 2 if np.iscomplexobj(pole) else 0.0
    if order % 2:  # N zeros for the N poles: the last section keeps one
        sos[:, -1, 1:3] = [1.0, 0.0]
    dc = np.prod(np.sum(sos[:, :, :3], axis=2) / np.sum(sos[:, :, 3:], axis=2), axis=1)
    sos[:, 0, :3] /= dc[:, None]
    return sos


def _steady_state(sos: np.ndarray) -> np.ndarray:
    """States (…, S, 2) of each section (transposed direct form II) in steady state for a unit
    step, the cascade's earlier sections scaling the input of later ones (the initial
    conditions of ``scipy.signal.sosfilt_zi``)."""
    b, a = sos[..., :3] / sos[..., 3:4], sos[..., 3:] / sos[..., 3:4]
    gain = b.sum(axis=-1) / a.sum(axis=-1)
    second = b[..., 2] - a[..., 2] * gain
    first = b[..., 1] + b[..., 2] - (a[..., 1] + a[..., 2]) * gain
    scale = np.cumprod(np.concatenate([np.ones_like(gain[..., :1]), gain[..., :-1]], axis=-1), -1)
    return np.stack([first, second], axis=-1) * scale[..., None]


def _zero_lag(sos: np.ndarray, steady: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Forward then backward pass along the last axis, each pass started in the steady state
    of its first sample (``scipy.signal.sosfiltfilt`` with ``padtype=None``)."""
    if len(sos) == 1:  # one biquad (order 2): lfilter runs it faster than sosfilt
        b, a, state = sos[0, :3], sos[0, 3:], steady[0]
        forward, _ = signal.lfilter(b, a, x, zi=state * x[:, :1])
        backward, _ = signal.lfilter(b, a, forward[:, ::-1], zi=state * forward[:, -1:])
    else:
        state = steady[:, None, :]
        forward, _ = signal.sosfilt(sos, x, zi=state * x[None, :, :1])
        backward, _ = signal.sosfilt(sos, forward[:, ::-1], zi=state * forward[None, :, -1:])
    return backward[:, ::-1]


def _noise_band_halves(
    run: np.ndarray, rate_hz: float, band_hz: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Mean power spectral density of each column of a run (n, K) in the lower and the upper
    half of ``band_hz``: Welch (1967) averaged periodograms, Hann segments of up to 256
    samples with the linear trend removed."""
    lo, hi = band_hz
    middle = 0.5 * (lo + hi)
    f, psd = signal.welch(run, fs=rate_hz, nperseg=min(run.shape[0], 256), detrend="linear", axis=0)
    return psd[(f >= lo) & (f < middle)].mean(axis=0), psd[(f >= middle) & (f <= hi)].mean(axis=0)


def _storage_rounding_rms(x: np.ndarray) -> np.ndarray:
    """Per column (K,) of x (T, K): the RMS of the rounding that storing its values in single
    precision (IEEE 754 binary32, C3D's float format; a TRC's text keeps fewer digits) leaves,
    q/√12 for the step q at the column's largest magnitude (Bennett 1948): no trial file
    resolves its points more finely."""
    with np.errstate(invalid="ignore"):
        largest = np.nanmax(np.abs(x), axis=0, initial=0.0)
    return np.spacing(largest.astype(np.float32)).astype(float) / math.sqrt(12.0)


FIT_BAND_STRIDE = 4  # residual analysis: the noise line is fitted to every 4th candidate


def residual_analysis(
    x: np.ndarray,
    rate_hz: float,
    *,
    order: int = 2,
    f_min_hz: float = 0.5,
    f_max_hz: float | None = None,
    step_hz: float | None = None,
    fit_from_hz: float | None = None,
    min_run_s: float = 1.0,
    max_run_s: float = 60.0,
    fallback_hz: float = WALKING_CUTOFF_HZ,
    trial: str = "signals",
    every_candidate: bool = False,
    names: Sequence[str] | None = None,
) -> ResidualAnalysis:
    """Residual analysis (Winter 2009, METHODS §4.4) of the columns of a (T,) or (T, K) group.

    Candidate cutoffs run from ``f_min_hz`` to ``f_max_hz`` (default 0.35·f_s, inside the
    corrected Butterworth's reach of 0.40·f_s for order 2) in steps of ``step_hz`` (default
    f_max/200). Each candidate filters with the Butterworth of ``order`` and the double-pass
    correction, the filter that will then be applied. The noise line is fitted from
    ``fit_from_hz`` (default f_max/2) to f_max, where a walking signal has no content left.
    Each column's cutoff is where R(f) first falls to its noise level (the line's intercept
    with a white-noise floor, the spectral bound below without one, see
    :class:`ResidualAnalysis`); a group with no power in the band at all takes ``fallback_hz``.
    Runs shorter than ``min_run_s`` are left out; with none left,
    TrialError(``trial``, cause). A run longer than ``max_run_s`` is analysed on its middle
    ``max_run_s``: R(f) is an average over time, which a minute of walking already estimates
    closely, and a 10-min trial then costs a minute's analysis.

    The cutoff needs R(f) on the fit band and, for each column, at its first candidate at or
    below its noise line and at the candidate before it. The line is fitted to every
    :data:`FIT_BAND_STRIDE`-th candidate of the band, f_max included (0.7 Hz apart at
    100 Hz: a straight line needs no finer sampling, and the band holds half of all
    candidates). R(f) falls as the cutoff rises (the double-pass Butterworth's |H|² grows
    with f_c at every frequency, so it removes less of every component), so each column's
    first candidate below the line is found by bisection between the filtered candidates
    that bracket it: about log₂ 200 ≈ 8 filterings per column, shared between columns,
    instead of one per candidate. The others are not filtered (NaN in ``residual``) unless
    ``every_candidate`` is set, which changes no result (tests/test_signals.py).

    What the crossing means: at R(f_c) = σ the power of the signal removed equals the noise
    power passed (Winter 2009, §3.4.4). With order 2 the filter still takes a few per cent
    off components well below its −3 dB point, so for a signal with a flat spectrum up to a
    sharp band edge the crossing moves above the edge as noise falls, less so with order 4
    (tests/test_signals.py measures both).

    Without a white-noise floor (data smoothed before release, as Nexus's Woltring (1986)
    spline or OpenSim's example files are, or noise-free simulations) the noise they still hold
    cannot be measured, but it can be bounded: white noise of RMS σ puts the one-sided power
    spectral density 2σ²/f_s at every frequency, so a column whose mean density over the upper
    half of the fit band is P̄ holds no white noise above σ_b = √(P̄·f_s/2)
    (``noise_bound_rms``; on white noise σ_b estimates σ itself). Nor does a stored value
    resolve less than its own rounding (:func:`_storage_rounding_rms`; this floor matters only
    for a column that is constant but for that rounding). Winter's criterion taken at that
    level, R(f_c) = max(σ_b, rounding), gives the lowest cutoff it would give for any white
    noise the data can hold: no more noise passes than his balance allows, and no more signal
    is taken off than that noise would justify (a fixed walking cutoff takes off signal the
    data's own smoothing kept). A column whose R(f) stays above the level up to f_max was
    smoothed well below f_max already and takes f_max: further filtering would only take
    signal off. The bound is on white noise: what an earlier filter left below its own cutoff
    is that filter's choice (Woltring's spline sets it from a stated noise level or by
    generalised cross-validation), and the rule keeps it.
    """
    correction = butterworth_correction(order)
    f_max = 0.35 * rate_hz if f_max_hz is None else f_max_hz
    _check_rate_and_cutoff(rate_hz, f_max, correction, "residual analysis")
    step = f_max / 200.0 if step_hz is None else step_hz
    freqs = np.arange(f_min_hz, f_max + step / 2.0, step)
    fit_from = f_max / 2.0 if fit_from_hz is None else fit_from_hz
    flat = x.reshape(x.shape[0], -1)
    min_length = math.ceil(min_run_s * rate_hz)
    max_length = max(min_length, math.floor(max_run_s * rate_hz))
    # columns sharing a run of finite samples are filtered together
    spans: dict[tuple[int, int], list[int]] = {}
    messages = []
    for col in range(flat.shape[1]):
        runs = [(int(a), int(b) + 1) for a, b in true_runs(np.isfinite(flat[:, col]))]
        kept = [r for r in runs if r[1] - r[0] >= min_length]
        if not kept:
            messages.append(
                f"{signal_label(col, names)}: no stretch of {min_length} samples "
                f"({min_run_s:g} s) without gaps, so Winter's residual analysis leaves it out"
            )
        for start, stop in kept:
            spare = max(0, stop - start - max_length)  # a long run: its middle max_run_s
            span = (start + spare // 2, stop - (spare - spare // 2))
            spans.setdefault(span, []).append(col)
    if not spans:
        raise TrialError(
            trial,
            f"residual analysis needs a run of {min_length} samples ({min_run_s:g} s) without "
            "gaps and found none; give [signals] cutoff_hz as a number",
        )
    counts = np.zeros(flat.shape[1])
    for (start, stop), cols in spans.items():
        counts[cols] += stop - start
    bank = butterworth_sos_bank(order, freqs / correction, rate_hz)
    steady = _steady_state(bank)
    settles = [math.ceil(3.0 * rate_hz / f) for f in freqs]
    reflections = []
    for (start, stop), cols in spans.items():
        n = stop - start
        raw = flat[start:stop][:, cols].T  # (K, n): time last, as sosfilt runs fastest
        widest = min(max(settles), n - 1)
        # each candidate's odd reflection is the middle of the widest one
        extended = np.ascontiguousarray(_odd_reflect(raw.T, widest).T)
        reflections.append((cols, n, raw, widest, extended))
    squares = np.zeros((freqs.size, flat.shape[1]))

    def filter_candidate(i: int) -> None:
        """Σ (raw − filtered)² of every column at candidate i, into ``squares[i]``."""
        for cols, n, raw, widest, extended in reflections:
            pad = min(settles[i], n - 1)
            padded = extended[:, widest - pad : widest + n + pad]
            smooth = _zero_lag(bank[i], steady[i], padded)[:, pad : pad + n]
            squares[i, cols] += np.sum((raw - smooth) ** 2, axis=1)

    def rms(rows: np.ndarray | slice) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(counts > 0, np.sqrt(squares[rows] / counts), np.nan)

    # The noise line needs R(f) over the fit band; a column's crossing needs R(f) at its first
    # candidate at or below the line and at the candidate before it, found by bisection.
    band = np.nonzero(freqs >= fit_from)[0]
    tail = np.zeros(freqs.size, dtype=bool)
    tail[band[(band[-1] - band) % FIT_BAND_STRIDE == 0]] = True  # f_max and every 4th below it
    for i in np.nonzero(tail)[0]:
        filter_candidate(i)
    analysed = np.nonzero(counts > 0)[0]
    noise = np.full(flat.shape[1], np.nan)
    in_band = rms(tail)
    for col in analysed:
        noise[col] = np.polyfit(freqs[tail], in_band[:, col], 1)[1]
    # the noise band's spectral fall, from run-length weighted PSDs of the lower and upper half
    halves = np.zeros((2, flat.shape[1]))
    for (start, stop), cols in spans.items():
        lower, upper = _noise_band_halves(flat[start:stop][:, cols], rate_hz, (fit_from, f_max))
        halves[:, cols] += (stop - start) * np.stack([lower, upper])
    with np.errstate(invalid="ignore", divide="ignore"):
        drop = np.where(counts > 0, 10.0 * np.log10(halves[0] / halves[1]), np.nan)
        bound = np.where(counts > 0, np.sqrt(0.5 * rate_hz * halves[1] / counts), np.nan)
    measured = drop[np.isfinite(drop)]  # NaN: no power at all in the band (constant column)
    group_drop = float(np.median(measured)) if measured.size else math.inf
    white_floor = group_drop <= WHITE_FLOOR_MAX_DROP_DB
    level = noise if white_floor else np.maximum(bound, _storage_rounding_rms(flat))
    computed = tail.copy()

    def first_below(col: int) -> int | None:
        """The first filtered candidate whose R(f) is at or below the column's noise level."""
        hits = np.flatnonzero(computed & (rms(slice(None))[:, col] <= level[col]))
        return int(hits[0]) if hits.size else None

    for col in analysed:
        j = first_below(col)
        while j is not None and j > 0 and not computed[j - 1]:
            above = np.flatnonzero(computed[:j])
            i = ((above[-1] if above.size else -1) + j) // 2
            filter_candidate(i)
            computed[i] = True
            j = first_below(col)
    if every_candidate:
        for i in np.nonzero(~computed)[0]:
            filter_candidate(i)
        computed[:] = True
    squares[~computed] = np.nan
    residual = rms(slice(None))
    cutoffs = np.full(flat.shape[1], np.nan)
    stays_above = []
    for col in analysed:
        r = residual[:, col]
        below = np.nonzero(r <= level[col])[0]
        if below.size == 0:
            cutoffs[col] = freqs[-1]
            stays_above.append(col)
            if white_floor:  # (expected without one: the summary line below counts them)
                messages.append(
                    f"{signal_label(col, names)}: Winter's residual never falls to the noise "
                    f"level up to the highest cutoff tried, {freqs[-1]:.3g} Hz, so its crossing "
                    "is taken as that"
                )
        elif below[0] == 0:
            cutoffs[col] = freqs[0]
            messages.append(
                f"{signal_label(col, names)}: Winter's residual is below the noise level already "
                f"at the lowest cutoff tried, {freqs[0]:.3g} Hz, so its crossing is taken as that"
            )
        else:
            j = below[0]
            # linear interpolation of R(f) = level between the two bracketing candidates
            cutoffs[col] = freqs[j - 1] + (r[j - 1] - level[col]) / (r[j - 1] - r[j]) * step
    crossing = float(np.nanmedian(cutoffs))
    band = f"the {fit_from:.3g}–{f_max:.3g} Hz noise band"
    if white_floor:
        cutoff, source = crossing, RESIDUAL_SOURCE
    elif measured.size:
        cutoff, source = crossing, NOISE_BOUND_SOURCE
        messages.append(
            f"no white-noise floor: the power spectrum falls {group_drop:.0f} dB across {band} "
            "(white noise: 0 dB), so the data were low-pass filtered already or hold no noise; "
            f"the white noise they can hold is at most {np.nanmedian(bound):.3g} RMS (median "
            f"over the signals, in the data's units), and Winter's criterion at that level gives "
            f"{crossing:.2f} Hz ({len(stays_above)} of {analysed.size} signals stay above it up "
            f"to the highest cutoff tried, {freqs[-1]:.3g} Hz)"
        )
    else:
        _check_rate_and_cutoff(rate_hz, fallback_hz, correction, "the residual-analysis fallback")
        cutoff = float(fallback_hz)
        origin = "Winter 2009 walking cutoff" if fallback_hz == WALKING_CUTOFF_HZ else "stated"
        source = f"fallback: no power in the noise band; {fallback_hz:g} Hz ({origin})"
        messages.append(
            f"the data hold no power in {band}: residual analysis is undefined; using the "
            f"fallback {fallback_hz:g} Hz"
        )
    return ResidualAnalysis(
        frequencies_hz=freqs,
        residual=residual,
        noise_rms=noise,
        noise_bound_rms=bound,
        noise_level_rms=level,
        column_cutoffs_hz=cutoffs,
        crossing_hz=crossing,
        cutoff_hz=cutoff,
        source=source,
        fit_band_hz=(float(fit_from), float(f_max)),
        order=order,
        noise_band_drop_db=drop,
        messages=tuple(messages),
    )


def residual_cutoff(x: np.ndarray, rate_hz: float, **options: Any) -> float:
    """The group cutoff (Hz) chosen by :func:`residual_analysis` (same keyword options)."""
    return residual_analysis(x, rate_hz, **options).cutoff_hz


# ---------------------------------------------------------------------------------------------
# The entry point


def differentiate(
    x: np.ndarray,
    rate_hz: float,
    settings: SignalsSettings,
    *,
    cutoff_hz: float | None = None,
    cycles: Sequence[tuple[float, float]] | None = None,
    start_time_s: float = 0.0,
    trial: str = "signals",
    names: Sequence[str] | None = None,
) -> Derivatives:
    """Smoothed ``x`` (T,) or (T, K) with first and second derivatives, by ``settings.method``.

    ``settings`` is the ``[signals]`` section: ``method``, ``cutoff_hz`` ("residual" or Hz),
    ``order`` (Butterworth), ``usui_kernel`` ("auto" picks the Table I kernel nearest the
    cutoff), ``savgol_polyorder``, ``fir_periods``, ``fir_window``, ``fallback_cutoff_hz`` (used
    when the group holds no power at all in the residual analysis's noise band). ``cutoff_hz``,
    when given, is a cutoff (Hz) decided before (by the residual analysis of another signal
    group of the trial) and replaces the section's; its source is then ``"config"`` unless the
    caller records another. ``cycles`` [(start_s, end_s), …] with ``start_time_s`` (time of
    sample 0) are used by the basis route. The residual analysis always uses the Butterworth of
    ``order`` (Winter's method), whichever route then differentiates; its result is kept in
    ``Derivatives.residual_analysis``. Raises ConfigError for an unknown method or an
    unreachable cutoff, TrialError(``trial``, …) when no run is long enough for the analysis.
    ``names`` (one per column, e.g. "right knee centre (vertical)") name the signals in the
    messages, which reach the user's report; without them a message says "column k".
    """
    method = settings.method
    if method not in METHODS:
        raise ConfigError(f"[signals] method must be one of {', '.join(METHODS)}; got {method!r}")
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2):
        raise ValueError(f"differentiate takes a (T,) or (T, K) array, got shape {x.shape}")
    order = int(settings.order)
    requested = settings.cutoff_hz if cutoff_hz is None else cutoff_hz
    analysis = None
    if requested == "residual":
        fallback = settings.fallback_cutoff_hz
        if not isinstance(fallback, int | float) or isinstance(fallback, bool):
            raise ConfigError(
                f"[signals] fallback_cutoff_hz must be a number in Hz; got {fallback!r}"
            )
        analysis = residual_analysis(
            x, rate_hz, order=order, fallback_hz=fallback, trial=trial, names=names
        )
        cutoff, source = analysis.cutoff_hz, analysis.source
    elif isinstance(requested, int | float) and not isinstance(requested, bool):
        cutoff, source = float(requested), "config"
    else:
        raise ConfigError(
            f'[signals] cutoff_hz must be "residual" or a number in Hz; got {requested!r}'
        )

    if method == "butterworth":
        out = butterworth(x, rate_hz, cutoff, order, names)
    elif method == "usui_amidror":
        _check_rate_and_cutoff(rate_hz, cutoff, 1.0, "usui_amidror")
        kernel = settings.usui_kernel
        out = usui_amidror(
            x,
            rate_hz,
            nearest_kernel_name(rate_hz, cutoff) if kernel == "auto" else kernel,
            names,
        )
    elif method == "fir":
        out = fir(
            x,
            rate_hz,
            cutoff,
            float(settings.fir_periods),
            settings.fir_window,
            names,
        )
    elif method == "savgol":
        out = savgol(x, rate_hz, cutoff, int(settings.savgol_polyorder), names)
    else:
        out = basis_route(x, rate_hz, cutoff, cycles, start_time_s, names)
    return replace(
        out,
        cutoff_hz=cutoff,
        cutoff_source=source,
        messages=(analysis.messages if analysis else ()) + out.messages,
        residual_analysis=analysis,
    )
