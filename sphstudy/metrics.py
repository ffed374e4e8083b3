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

import numpy as np

__all__ = ["partial_sums", "finish", "error_norms", "conservation_sums", "conservation",
           "SUM_KEYS", "MAX_KEYS"]  # fmt: skip

SUM_KEYS = ("volume", "sq_error", "sq_exact", "sq_smoothing", "sq_discretisation")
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
    if estimate.ndim == 1:
        estimate, exact = estimate[:, None], exact[:, None]
    err = estimate - exact
    sq = np.sum(err * err, axis=1)
    out = {
        "volume": float(np.sum(volumes)),
        "sq_error": float(np.sum(volumes * sq)),
        "sq_exact": float(np.sum(volumes * np.sum(exact * exact, axis=1))),
        "max_error": float(np.sqrt(sq.max())) if sq.size else 0.0,
        "sq_smoothing": np.nan,
        "sq_discretisation": np.nan,
    }
    if smoothing_factor is not None:
        smooth = (smoothing_factor - 1.0) * exact
        disc = err - smooth
        out["sq_smoothing"] = float(np.sum(volumes * np.sum(smooth * smooth, axis=1)))
        out["sq_discretisation"] = float(np.sum(volumes * np.sum(disc * disc, axis=1)))
    return out


def finish(sums: dict, scale: float) -> dict:
    """Norms from reduced sums; ``scale`` is A₀|k| (the gradient scale)."""
    vol = sums["volume"]
    with np.errstate(invalid="ignore", divide="ignore"):
        return {
            "l2": float(np.sqrt(sums["sq_error"] / vol) / scale),
            "l2_relative": float(np.sqrt(sums["sq_error"] / sums["sq_exact"])),
            "linf": float(sums["max_error"] / scale),
            "l2_smoothing": float(np.sqrt(sums["sq_smoothing"] / vol) / scale),
            "l2_discretisation": float(np.sqrt(sums["sq_discretisation"] / vol) / scale),
        }


def error_norms(estimate, exact, volumes, scale, smoothing_factor=None) -> dict:
    """Single-rank convenience: :func:`finish` of :func:`partial_sums`."""
    return finish(partial_sums(estimate, exact, volumes, smoothing_factor), scale)


def conservation_sums(estimate, volumes) -> dict:
    """Σ_a V_a ĝ_a (per component) and Σ_a V_a |ĝ_a| on this rank's targets."""
    estimate = np.asarray(estimate, dtype=float)
    out = {f"sum_{i}": float(np.sum(volumes * estimate[:, i])) for i in range(estimate.shape[1])}
    out["sum_abs"] = float(np.sum(volumes * np.sqrt(np.sum(estimate * estimate, axis=1))))
    return out


def conservation(sums: dict) -> float:
    """|Σ_a V_a ĝ_a| / Σ_a V_a |ĝ_a| from reduced :func:`conservation_sums`."""
    vector = np.array([v for k, v in sorted(sums.items()) if k != "sum_abs"])
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(np.sqrt(np.sum(vector * vector)) / sums["sum_abs"])
