"""Basis-function fitting by SVD least squares, with analytic derivatives.

A signal y(t) sampled at times tᵢ is written as a weighted sum of known functions,
y(t) ≈ Σₖ cₖ φₖ(t), and the weights are found by linear least squares. Flashner, Beuter & Arabyan
(1987) fit gait joint angles this way (Fourier series on the gait-cycle period, and the cycloid
"joint programs") and rank the terms by how much each contributes. The solution is taken from the
singular value decomposition A = U Σ Vᵀ of the design matrix (METHODS §5):

    c = Σ_{σᵢ > rcond·σ_max} (uᵢᵀ y / σᵢ) vᵢ

Because every φₖ is known in closed form, the fitted curve's first and second derivatives are
exact (no finite differences): ẏ = Σ cₖ φₖ′(t), ÿ = Σ cₖ φₖ″(t).

Conventions: times in seconds; every term lives on a window [t_start, t_start + span_s]. Fourier
and cycloid terms take span_s as their period (phase zero at t_start); Legendre polynomials map the
window onto τ ∈ [−1, 1]; the trend term is (t − t_start) in seconds. Columns are scaled to unit
RMS over the fitted samples before the SVD, so the rank, the condition number and the ranking of
terms do not depend on the units of t or y.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.polynomial import legendre as npleg

if TYPE_CHECKING:
    import pandas as pd

TERM_KINDS = ("constant", "trend", "cos", "sin", "cycloid_ramp", "cycloid_cos", "legendre")


@dataclass(frozen=True)
class Term:
    """One basis function φ(t) on the window [t_start, t_start + span_s].

    ``kind`` is one of :data:`TERM_KINDS`; ``k`` is the harmonic number (Fourier, cycloid) or the
    polynomial degree (Legendre).
    """

    kind: str
    k: int
    t_start: float
    span_s: float

    @property
    def name(self) -> str:
        return {
            "constant": "constant",
            "trend": "trend",
            "cos": f"cos{self.k}",
            "sin": f"sin{self.k}",
            "cycloid_ramp": f"cycloid_ramp{self.k}",
            "cycloid_cos": f"cycloid_cos{self.k}",
            "legendre": f"P{self.k}",
        }[self.kind]

    def __call__(self, t: np.ndarray, deriv: int = 0) -> np.ndarray:
        """φ(t), φ′(t) or φ″(t) (``deriv`` = 0, 1, 2), in units of 1/sᵈᵉʳⁱᵛ."""
        if deriv not in (0, 1, 2):
            raise ValueError(f"deriv must be 0, 1 or 2, not {deriv}")
        tau = np.asarray(t, dtype=float) - self.t_start
        one = np.ones_like(tau)
        if self.kind == "constant":
            return one if deriv == 0 else 0.0 * one
        if self.kind == "trend":
            return (tau, one, 0.0 * one)[deriv]
        if self.kind == "legendre":
            gain = 2.0 / self.span_s  # dτ/dt for τ = 2(t − t_start)/span − 1
            poly = npleg.Legendre.basis(self.k).deriv(deriv)
            return poly(gain * tau - 1.0) * gain**deriv
        w = 2.0 * np.pi * self.k / self.span_s
        c, s = np.cos(w * tau), np.sin(w * tau)
        table = {
            "cos": (c, -w * s, -(w**2) * c),
            "sin": (s, w * c, -(w**2) * s),
            # rolling-point cycloid, METHODS §5: ωt − sin ωt and 1 − cos ωt
            "cycloid_ramp": (w * tau - s, w * (1.0 - c), w**2 * s),
            "cycloid_cos": (1.0 - c, w * s, w**2 * c),
        }
        return table[self.kind][deriv]


def design_matrix(terms: Sequence[Term], t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """The (N, K) matrix of every term (or its derivative) at the times ``t``."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([term(t, deriv) for term in terms]) if terms else np.empty((t.size, 0))


def fourier_terms(t_start: float, period_s: float, harmonics: int) -> list[Term]:
    """cos kωτ, sin kωτ for k = 1…harmonics, ω = 2π/period (the constant is a separate term)."""
    return [
        Term(kind, k, t_start, period_s) for k in range(1, harmonics + 1) for kind in ("cos", "sin")
    ]


def cycloid_terms(t_start: float, period_s: float, harmonics: int = 1) -> list[Term]:
    """The cycloid pair kωτ − sin kωτ and 1 − cos kωτ for k = 1…harmonics."""
    return [
        Term(kind, k, t_start, period_s)
        for k in range(1, harmonics + 1)
        for kind in ("cycloid_ramp", "cycloid_cos")
    ]


def legendre_terms(
    t_start: float, span_s: float, max_degree: int, min_degree: int = 2
) -> list[Term]:
    """Legendre polynomials Pₙ(τ), n = min_degree…max_degree, τ ∈ [−1, 1] over the window.

    ``min_degree`` defaults to 2 because P₀ and P₁ span the same space as the constant and trend.
    """
    return [Term("legendre", n, t_start, span_s) for n in range(min_degree, max_degree + 1)]


@dataclass(frozen=True)
class BasisSpec:
    """Which terms to use on a window: constant, trend, Fourier, cycloid and Legendre terms."""

    harmonics: int = 5
    cycloid_harmonics: int = 0
    legendre_degree: int = 0
    constant: bool = True
    trend: bool = True

    def terms(self, t_start: float, t_end: float) -> list[Term]:
        """The terms for the window [t_start, t_end] (its length is the Fourier period)."""
        span = float(t_end - t_start)
        if not span > 0:
            raise ValueError(f"empty fit window {t_start}–{t_end} s")
        out = [Term("constant", 0, t_start, span)] if self.constant else []
        if self.trend:
            out.append(Term("trend", 1, t_start, span))
        out += fourier_terms(t_start, span, self.harmonics)
        out += cycloid_terms(t_start, span, self.cycloid_harmonics)
        out += legendre_terms(t_start, span, self.legendre_degree)
        return out


@dataclass(frozen=True)
class BasisFit:
    """A least-squares fit y(t) ≈ Σ cₖ φₖ(t) and what is needed to judge it.

    ``column_rms`` is the RMS of each φₖ over the fitted samples, so ``coefficients · column_rms``
    are the coefficients on unit-RMS columns: the RMS size of each term's contribution, in the
    units of y. ``condition_number`` and ``singular_values`` are those of the unit-RMS design.
    """

    terms: tuple[Term, ...]
    coefficients: np.ndarray
    column_rms: np.ndarray
    singular_values: np.ndarray
    rank: int
    condition_number: float
    residual_rms: float
    t_fit: np.ndarray  # the times that entered the fit (finite samples of y)
    y_fit: np.ndarray

    @property
    def names(self) -> list[str]:
        return [term.name for term in self.terms]

    def evaluate(self, t: np.ndarray, deriv: int = 0) -> np.ndarray:
        """The fitted curve (deriv 0) or its exact first/second time derivative at ``t``."""
        return design_matrix(self.terms, t, deriv) @ self.coefficients

    def covariance(self) -> np.ndarray:
        """cov(c) = s²·V Σ⁻² Vᵀ with s² = ‖y − A c‖² / (N − rank) (METHODS §5), in the units of
        the coefficients; singular values below the fit's rank are left out."""
        scale = np.where(self.column_rms > 0, self.column_rms, 1.0)
        _, sv, vt = np.linalg.svd(
            design_matrix(self.terms, self.t_fit) / scale, full_matrices=False
        )
        vt = vt[: self.rank]
        dof = self.t_fit.size - self.rank
        s2 = self.residual_rms**2 * self.t_fit.size / dof if dof > 0 else np.nan
        return s2 * (vt.T / sv[: self.rank] ** 2) @ vt / np.outer(scale, scale)

    @property
    def contributions(self) -> np.ndarray:
        """|cₖ|·RMS(φₖ): each term's RMS contribution over the fit window (units of y)."""
        return np.abs(self.coefficients) * self.column_rms


def least_squares(
    design: np.ndarray, y: np.ndarray, rcond: float | None = None
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """SVD least squares on unit-RMS columns: coefficients (K,) or (K, M) for y (N,) or (N, M),
    the columns' RMS, the rank and the singular values of the scaled design."""
    column_rms = np.sqrt(np.mean(design**2, axis=0))
    scale = np.where(column_rms > 0, column_rms, 1.0)
    scaled_coef, _, rank, sv = np.linalg.lstsq(design / scale, y, rcond=rcond)
    return (scaled_coef.T / scale).T, column_rms, int(rank), sv


def fit_basis(
    t: np.ndarray, y: np.ndarray, terms: Sequence[Term], rcond: float | None = None
) -> BasisFit:
    """Least-squares fit of ``y(t)`` on ``terms`` by SVD (Flashner et al. 1987; METHODS §5).

    Non-finite samples of ``y`` are left out (least squares does not need uniform sampling).
    ``rcond`` is numpy.linalg.lstsq's cut for small singular values (None: machine ε × max(N, K)).
    Raises ValueError when there are fewer finite samples than terms.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t and y must be 1-D of the same length, got {t.shape} and {y.shape}")
    keep = np.isfinite(y) & np.isfinite(t)
    t_fit, y_fit = t[keep], y[keep]
    if t_fit.size < len(terms):
        raise ValueError(f"{t_fit.size} finite samples cannot determine {len(terms)} basis terms")
    design = design_matrix(terms, t_fit)
    coefficients, column_rms, rank, sv = least_squares(design, y_fit, rcond)
    residual = y_fit - design @ coefficients
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    return BasisFit(
        terms=tuple(terms),
        coefficients=coefficients,
        column_rms=column_rms,
        singular_values=sv,
        rank=int(rank),
        condition_number=condition,
        residual_rms=float(np.sqrt(np.mean(residual**2))),
        t_fit=t_fit,
        y_fit=y_fit,
    )


def dominance_records(fit: BasisFit) -> list[dict[str, Any]]:
    """The terms ranked by their contribution on unit-RMS columns, largest first, one record
    each: ``term``, ``coefficient`` (as fitted, units of y per unit of φ), ``contribution_rms``
    (|cₖ|·RMS(φₖ), units of y), ``share`` (contribution² over the sum of contributions², so the
    shares add up to 1) and ``cumulative_share``."""
    contrib = fit.contributions
    total = float(np.sum(contrib**2))
    order = np.argsort(-contrib, kind="stable")
    share = contrib[order] ** 2 / total if total > 0 else np.zeros(len(order))
    cumulative = np.cumsum(share)
    return [
        {
            "term": fit.names[i],
            "coefficient": float(fit.coefficients[i]),
            "contribution_rms": float(contrib[i]),
            "share": float(share[k]),
            "cumulative_share": float(cumulative[k]),
        }
        for k, i in enumerate(order)
    ]


def dominance_table(fit: BasisFit) -> pd.DataFrame:
    """:func:`dominance_records` as a table (pandas is imported only here)."""
    import pandas as pd

    return pd.DataFrame(dominance_records(fit))


def drop_terms(fit: BasisFit, threshold: float, refit: bool = False) -> tuple[BasisFit, float]:
    """Drop the terms whose contribution (|cₖ|·RMS φₖ) is below ``threshold`` (units of y).

    Returns the reduced fit and the RMS error this adds, exactly:

    * ``refit=False`` keeps the other coefficients. The least-squares residual r is orthogonal to
      every column, so ‖r + A_d c_d‖² = ‖r‖² + ‖A_d c_d‖²: the added RMS error is the RMS of the
      dropped part A_d c_d, and the new residual RMS is √(old² + added²).
    * ``refit=True`` fits the remaining terms again; the added error is √(new² − old²).
    """
    keep = fit.contributions >= threshold
    kept_terms = [term for term, k in zip(fit.terms, keep, strict=True) if k]
    if refit:
        reduced = fit_basis(fit.t_fit, fit.y_fit, kept_terms)
        added = float(np.sqrt(max(reduced.residual_rms**2 - fit.residual_rms**2, 0.0)))
        return reduced, added
    dropped_part = design_matrix(fit.terms, fit.t_fit)[:, ~keep] @ fit.coefficients[~keep]
    added = float(np.sqrt(np.mean(dropped_part**2))) if dropped_part.size else 0.0
    reduced = replace(
        fit,
        terms=tuple(kept_terms),
        coefficients=fit.coefficients[keep],
        column_rms=fit.column_rms[keep],
        residual_rms=float(np.hypot(fit.residual_rms, added)),
    )
    return reduced, added


def fit_cycles(
    t: np.ndarray, y: np.ndarray, cycles: Sequence[tuple[float, float]], spec: BasisSpec
) -> list[BasisFit]:
    """One fit per cycle (start_time, end_time) in seconds, the samples with start ≤ t ≤ end.

    Each cycle gets its own terms: the Fourier period is that cycle's duration.
    """
    t = np.asarray(t, dtype=float)
    fits = []
    for start, end in cycles:
        inside = (t >= start) & (t <= end)
        fits.append(
            fit_basis(t[inside], np.asarray(y, dtype=float)[inside], spec.terms(start, end))
        )
    return fits


def fit_trial(t: np.ndarray, y: np.ndarray, spec: BasisSpec) -> BasisFit:
    """One fit over the whole record (the Fourier period is the record length)."""
    t = np.asarray(t, dtype=float)
    return fit_basis(t, y, spec.terms(float(t[0]), float(t[-1])))
