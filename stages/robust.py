"""Robust statistics shared by the stages: a normal-consistent scale from the median absolute
deviation (MAD), the white-noise level of a series from its second differences, and the weights
and loss of the Huber and Tukey M-estimators (Huber 1964; Beaton & Tukey 1974).

Why numpy rather than scipy here: ``scipy.stats.median_abs_deviation(x, scale="normal")``
divides by Phi^-1(3/4) = 0.6744897501960817, i.e. multiplies by 1.482602218505602, where fuse's
settings were measured with 1.4826; the full constant moved every fused trajectory of the sample
clips in its last written digits (up to 1e-6 m), so 1.4826 stays. Most residuals here are taken
about zero (a fit's), not about their median as scipy's are. scipy has neither Huber IRLS weights
nor Tukey's biweight loss.
"""
from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826
"""Sigma of a normal distribution per median absolute deviation (1 / Phi^-1(3/4), rounded)."""
TUKEY_C = 4.685
"""Biweight tuning constant in sigmas (95% efficiency on Gaussian residuals)."""


def mad_sigma(residuals: np.ndarray, axis: int | None = None):
    """Robust sigma of residuals about zero, 1.4826 median |r| (Hampel's MAD when the residuals are
    taken about their median); NaN marks a missing residual and is left out."""
    return MAD_TO_SIGMA * np.nanmedian(np.abs(residuals), axis=axis)


def white_noise_sigma(series: np.ndarray) -> float:
    """Noise sigma of a regularly sampled series on a smooth signal: the MAD sigma of its second
    differences / sqrt(6), since x_(i+1) - 2 x_i + x_(i-1) of white noise has variance 6 sigma^2
    and cancels a constant slope; NaN samples are dropped, NaN when fewer than three remain."""
    d2 = np.diff(series[np.isfinite(series)], 2)
    return float(mad_sigma(d2) / np.sqrt(6)) if len(d2) else np.nan


def huber_weights(r_normalised: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights of the Huber loss: 1 inside k, k/|r| outside."""
    a = np.abs(r_normalised)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def tukey_cost(u: np.ndarray, c: float = TUKEY_C) -> np.ndarray:
    """Twice Tukey's biweight loss of normalised residuals, c^2/3 (1 - (1 - (u/c)^2)^3) inside c and
    c^2/3 beyond: about u^2 near zero, like a chi-square term, and capped for an outlier."""
    return np.where(np.abs(u) < c, 1 - (1 - (u / c) ** 2) ** 3, 1.0) * c**2 / 3
