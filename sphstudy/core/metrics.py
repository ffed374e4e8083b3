r"""Error norms of a gradient estimate, as partial sums that reduce over ranks.

For errors :math:`\mathbf e_a = \widehat{\nabla A}_a - \nabla A(\mathbf x_a)`:

* non-dimensional L2: :math:`\sqrt{\sum_a V_a|\mathbf e_a|^2/\sum_a V_a}\,/\,(A_0|\mathbf k|)`
* relative L2: :math:`\sqrt{\sum_a V_a|\mathbf e_a|^2/\sum_a V_a|\nabla A_a|^2}`
* L∞: :math:`\max_a|\mathbf e_a|/(A_0|\mathbf k|)`

the conservation residual :math:`|\sum_a V_a\widehat{\nabla A}_a| / \sum_a V_a
|\widehat{\nabla A}_a|` (zero to round-off for the antisymmetric "+" form on a
periodic box, where every pair appears from both sides), and, for sinusoids, the
split of :math:`\mathbf e_a` into the smoothing error
:math:`(\hat W(kh) - 1)\nabla A_a` (the continuous convolution error) and the
discretisation error (the rest).  Each rank computes :func:`partial_sums`;
the sums (and the maxima) are reduced and then :func:`finish` takes roots, so
the result does not depend on the split beyond round-off.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["partial_sums", "finish", "error_norms", "conservation_sums", "conservation",
           "condition_counts", "condition_stats", "sampled_l2_stderr", "SUM_KEYS", "MAX_KEYS",
           "CONDITION_BINS_PER_DECADE", "log_counts", "log_quantile", "NORMS",
           "SPLIT_NORMS", "DISORDER_STATISTICS"]  # fmt: skip

# What a campaign's ``disorder_statistics`` setting may name (sphstudy.particles.disorder):
# the per-kernel statistics of the two sums, and the nearest distance (per set).
DISORDER_STATISTICS = ("zeroth_moment", "matrix_deviation", "nearest")

SUM_KEYS = ("volume", "sq_error", "sq_exact", "sq_smoothing", "sq_discretisation",
            "sq4_error", "count")
MAX_KEYS = ("max_error",)


def partial_sums(estimate, exact, volumes, smoothing_factor=None) -> dict:
    """Volume-weighted sums of squared errors on this rank's particles.

    Parameters
    ----------
    estimate, exact : (n, d) or (n,) arrays
    volumes : (n,) array
    smoothing_factor : float, optional
        Ŵ(kh) for a sinusoid, to split the error; omitted otherwise.
    """
    estimate = np.asarray(estimate, dtype=float)
    exact = np.asarray(exact, dtype=float)
    volumes = np.asarray(volumes, dtype=float)
    if estimate.ndim == 1:
        estimate, exact = estimate[:, None], exact[:, None]
    # per-target squares by einsum and volume-weighted sums by dot: no (n, d) temporaries
    # beyond the error itself (and the discretisation part, which must be formed: it is
    # the error less the smoothing part, often far smaller than either)
    err = estimate - exact
    sq = np.einsum("ij,ij->i", err, err)
    sq_exact = np.einsum("ij,ij->i", exact, exact)
    out = {
        "volume": float(np.sum(volumes)),
        "sq_error": float(volumes @ sq),
        "sq_exact": float(volumes @ sq_exact),
        "max_error": float(np.sqrt(sq.max())) if sq.size else 0.0,
        "sq4_error": float((volumes * sq) @ sq),  # for the sampling uncertainty
        "count": float(sq.size),
        "sq_smoothing": np.nan,
        "sq_discretisation": np.nan,
    }
    if smoothing_factor is not None:
        factor = np.asarray(smoothing_factor, dtype=float) - 1.0  # a scalar or (n, 1)
        out["sq_smoothing"] = float(np.sum(volumes * sq_exact * (factor * factor).ravel()))
        err -= factor * exact  # now the discretisation part
        out["sq_discretisation"] = float(volumes @ np.einsum("ij,ij->i", err, err))
    return out


def _l2(s, scale):
    return np.sqrt(s["sq_error"] / s["volume"]) / scale


def _l2_relative(s, scale):
    return np.sqrt(s["sq_error"] / s["sq_exact"])


def _linf(s, scale):
    return s["max_error"] / scale


def _l2_smoothing(s, scale):
    return np.sqrt(s["sq_smoothing"] / s["volume"]) / scale


def _l2_discretisation(s, scale):
    return np.sqrt(s["sq_discretisation"] / s["volume"]) / scale


# Each norm of an estimate's error, from the reduced :data:`SUM_KEYS` and :data:`MAX_KEYS`
# (numpy float64: 0/0 is NaN, not an error) and the scale A₀|k|.  A norm added here is
# computed for every case and stored with its record; its entry in
# sphstudy.campaign.schema gives it a unit, labels and a /table column.
NORMS = {"l2": _l2, "l2_relative": _l2_relative, "linf": _linf,
         "l2_smoothing": _l2_smoothing, "l2_discretisation": _l2_discretisation}  # fmt: skip
# the norms of the error's split into smoothing and discretisation parts: defined only
# where a sinusoid's Ŵ(kh) is known (partial_sums' smoothing_factor), NaN elsewhere
SPLIT_NORMS = ("l2_smoothing", "l2_discretisation")


def finish(sums: dict, scale: float) -> dict:
    """Every norm of :data:`NORMS` from reduced sums; ``scale`` is A₀|k| (the gradient scale)."""
    sums = {k: np.float64(v) for k, v in sums.items()}
    with np.errstate(invalid="ignore", divide="ignore"):
        return {name: float(norm(sums, scale)) for name, norm in NORMS.items()}


def sampled_l2_stderr(sums: dict, scale: float) -> float:
    r"""Standard error of the L2 norm when the targets are a random sample of the box.

    With :math:`m = \sum V|e|^2/\sum V` and :math:`m_4 = \sum V|e|^4/\sum V` over N
    sampled targets, the mean has standard error :math:`s = \sqrt{(m_4 - m^2)/(N-1)}`
    and, by the delta method, :math:`L_2 = \sqrt m/(A_0|k|)` has
    :math:`s/(2\sqrt m\,A_0|k|)`.  (Volumes enter as weights; with nominal volumes
    this is the textbook standard error of a sample mean.)
    """
    n = sums["count"]
    if n < 2:
        return math.nan
    m = sums["sq_error"] / sums["volume"]
    m4 = sums["sq4_error"] / sums["volume"]
    if not m > 0:
        return math.nan
    return math.sqrt(max(m4 - m * m, 0.0) / (n - 1)) / (2.0 * math.sqrt(m)) / scale


def error_norms(estimate, exact, volumes, scale, smoothing_factor=None) -> dict:
    """Single-rank convenience: :func:`finish` of :func:`partial_sums`."""
    return finish(partial_sums(estimate, exact, volumes, smoothing_factor), scale)


def conservation_sums(estimate, volumes) -> dict:
    """Σ_a V_a ĝ_a (per component) and Σ_a V_a |ĝ_a| on this rank's targets."""
    estimate = np.asarray(estimate, dtype=float)
    volumes = np.asarray(volumes, dtype=float)
    out = {f"sum_{i}": float(v) for i, v in enumerate(volumes @ estimate)}
    out["sum_abs"] = float(volumes @ np.sqrt(np.einsum("ij,ij->i", estimate, estimate)))
    return out


def conservation(sums: dict) -> float:
    """|Σ_a V_a ĝ_a| / Σ_a V_a |ĝ_a| from reduced :func:`conservation_sums`."""
    vector = np.array([v for k, v in sorted(sums.items()) if k != "sum_abs"])
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(np.sqrt(np.sum(vector * vector)) / sums["sum_abs"])


# κ₁ ≥ 1 always; values above 1e20 (far past any fallback limit) share the last
# bin, so a quantile there reads 1e20 (the maximum is exact).  Quantiles are read off
# this histogram so that they reduce over ranks exactly (integer counts) and do not
# depend on the split.
CONDITION_BINS_PER_DECADE = 100
_CONDITION_DECADES = 20


def condition_counts(cond, limit) -> np.ndarray:
    """Partial counts of condition numbers on this rank, to be summed over ranks.

    Returns an integer array: a histogram of log10 κ₁ in bins of 1/100 decade
    over [1, 10^20] (values above go to the last bin), then the number of
    infinite, NaN, and ill-conditioned (κ₁ > ``limit`` or not finite) values.
    """
    cond = np.asarray(cond, dtype=float)
    finite = cond[np.isfinite(cond)]
    n_bins = CONDITION_BINS_PER_DECADE * _CONDITION_DECADES
    index = np.floor(np.log10(np.maximum(finite, 1.0)) * CONDITION_BINS_PER_DECADE)
    hist = np.bincount(np.minimum(index.astype(np.int64), n_bins - 1), minlength=n_bins)
    n_inf = int(np.count_nonzero(np.isinf(cond)))
    n_nan = int(np.count_nonzero(np.isnan(cond)))
    with np.errstate(invalid="ignore"):
        n_ill = int(np.count_nonzero(~(cond <= limit)))
    return np.concatenate([hist, [n_inf, n_nan, n_ill]]).astype(np.int64)


def condition_stats(counts, maximum) -> dict:
    """Median, 99th percentile, maximum and ill-conditioned count from reduced counts.

    The quantiles are the upper edges of the histogram bins where the cumulative
    count first reaches the quantile, capped at the maximum (so they over-state by
    at most 1/100 decade, 2.3%); infinite and NaN values rank above every finite
    one.  ``maximum`` is the exact reduced maximum of the finite values.
    """
    counts = np.asarray(counts, dtype=np.int64)
    hist, n_inf, n_nan, n_ill = counts[:-3], counts[-3], counts[-2], counts[-1]
    n = int(hist.sum() + n_inf + n_nan)
    cumulative = np.cumsum(hist)

    worst = float("nan") if n_nan else float("inf") if n_inf else float(maximum)

    def quantile(q):
        if n == 0:
            return float("nan")
        i = int(np.searchsorted(cumulative, q * n))  # first bin with cumulative ≥ q n
        if i >= hist.size:
            return float("inf")
        edge = float(10.0 ** ((i + 1) / CONDITION_BINS_PER_DECADE))
        return min(edge, float(maximum))

    return {"cond_median": quantile(0.5), "cond_p99": quantile(0.99),
            "cond_max": worst if n else float("nan"), "ill_conditioned": int(n_ill)}


# Positive diagnostics (disorder statistics) from 1e-18 to 1e6 at 1/100 decade: values at or
# below the floor share the first bin, so a round-off-level residual reads as ≤ 1e-18.
LOG_FLOOR_DECADE = -18
_LOG_DECADES = 24


def log_counts(values) -> np.ndarray:
    """Partial histogram of log10 of non-negative ``values`` (to be summed over ranks).

    Bins of 1/100 decade over [1e-18, 1e6] (values outside go to the end bins), then the
    number of non-finite values.
    """
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    n_bins = CONDITION_BINS_PER_DECADE * _LOG_DECADES
    with np.errstate(divide="ignore"):
        index = np.floor((np.log10(np.maximum(finite, 10.0**LOG_FLOOR_DECADE)) - LOG_FLOOR_DECADE)
                         * CONDITION_BINS_PER_DECADE)  # fmt: skip
    hist = np.bincount(np.clip(index.astype(np.int64), 0, n_bins - 1), minlength=n_bins)
    return np.concatenate([hist, [values.size - finite.size]]).astype(np.int64)


def log_quantile(counts, q: float, lowest=0.0, highest=np.inf) -> float:
    """The q-quantile read off reduced :func:`log_counts`: the upper edge of its bin.

    Clipped to the exact reduced extremes ``lowest`` and ``highest`` of the values, so it
    is exact where they agree (a perfect lattice) and over-states by at most 1/100 decade
    (2.3%) otherwise; NaN when nothing was counted, inf when the quantile falls among
    the non-finite values.
    """
    counts = np.asarray(counts, dtype=np.int64)
    hist, n_bad = counts[:-1], int(counts[-1])
    n = int(hist.sum()) + n_bad
    if n == 0:
        return float("nan")
    i = int(np.searchsorted(np.cumsum(hist), q * n))
    if i >= hist.size:
        return float("inf")
    edge = float(10.0 ** (LOG_FLOOR_DECADE + (i + 1) / CONDITION_BINS_PER_DECADE))
    return float(min(max(edge, lowest), highest))
