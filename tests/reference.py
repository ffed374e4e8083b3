"""Slow, readable numpy references of every estimator, for tests only.

Dense pair arrays, no cell lists; Shepard and rk1 gradients are obtained by
complex-step differentiation of their interpolants written from the
definitions (Squire & Trapp 1998), so they share no algebra with the fused
numba pass.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reference_gradient", "reference_laplacian", "reference_matrices"]

_STEP = 1e-30


def _pair_h(h, n_targets):
    """``h`` per (target, particle) pair: a scalar, or ``(form, hs)`` with an h per particle.

    The forms of :mod:`sphstudy.core.estimators` written from their definitions; ``mean_kernel``
    gives the pair of smoothing lengths whose kernels are averaged.
    """
    if not isinstance(h, tuple):
        return (h,)
    form, hs = h
    ha, hb = hs[:n_targets, None], hs[None, :]
    return {"gather": (ha,), "scatter": (hb,), "mean_h": ((ha + hb) / 2,),
            "mean_kernel": (ha, hb)}[form]


def _pairs(targets, positions, kernel, h, dim):
    """x_a − x_b, r, W and ∇_a W of every (target, particle) pair; ``h`` as in _pair_h."""
    hs = _pair_h(h, targets.shape[0])
    if len(hs) > 1:  # ½[W(h_a) + W(h_b)]
        parts = [_pairs(targets, positions, kernel, one, dim) for one in hs]
        x, r = parts[0][:2]
        return x, r, sum(p[2] for p in parts) / 2, sum(p[3] for p in parts) / 2
    h = hs[0]
    x = targets[:, None, :] - positions[None, :, :]  # x_a - x_b
    r = np.sqrt(np.sum(x * x, axis=2))
    q = r / h
    w = kernel.w(q, dim) / h**dim
    dwdr = kernel.dw_dq(q, dim) / h ** (dim + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        grad = np.where(r[..., None] > 0, dwdr[..., None] * x / r[..., None], 0.0)
    return x, r, np.broadcast_to(w, r.shape), grad


def _shepard_value(point, positions, volumes, values, kernel, h, dim):
    x = point[None, :] - positions
    q = np.sqrt(np.sum(x * x, axis=1)) / h
    w = kernel.w(q, dim) / h**dim
    return np.sum(volumes * values * w) / np.sum(volumes * w)


def _rk1_value(point, positions, volumes, values, kernel, h, dim):
    x = point[None, :] - positions
    q = np.sqrt(np.sum(x * x, axis=1)) / h
    w = kernel.w(q, dim) / h**dim
    m0 = np.sum(volumes * w)
    m1 = np.einsum("b,bi->i", volumes * w, x)
    m2 = np.einsum("b,bi,bj->ij", volumes * w, x, x)
    b_vec = -np.linalg.solve(m2, m1)
    amp = 1.0 / (m0 + b_vec @ m1)
    w_rk = amp * (1.0 + x @ b_vec) * w
    return np.sum(volumes * values * w_rk)


def _complex_step_gradient(value_fn, targets, positions, volumes, values, kernel, h, dim):
    out = np.zeros(targets.shape)
    for a, point in enumerate(targets):
        for g in range(dim):
            p = point.astype(complex)
            p[g] += 1j * _STEP
            out[a, g] = value_fn(p, positions, volumes, values, kernel, h, dim).imag / _STEP
    return out


def reference_gradient(name, positions, n_targets, volumes, values, kernel, h):
    """Gradient estimate ``name`` at the first ``n_targets`` particles (see operators).

    ``h``: a scalar, or ``(h_form, h per particle)`` for every estimator but ``rk1``,
    which takes a scalar.  With a scalar h, ``shepard`` and ``rk1`` are complex-step
    derivatives of their interpolants; with an h per particle, ``shepard`` is the
    derivative of Σ_b V_b f_b W_ab / Σ_b V_b W_ab at the form's pair smoothing lengths
    held fixed, (Σ V f ∇W − f̄ Σ V ∇W) / Σ V W with f̄ the interpolant.
    """
    dim = positions.shape[1]
    targets = positions[:n_targets]
    if name == "shepard" and isinstance(h, tuple):
        _, _, w, grad = _pairs(targets, positions, kernel, h, dim)
        s0 = np.sum(volumes * w, axis=1)
        interp = np.sum(volumes * values * w, axis=1) / s0
        g = np.einsum("b,abi->ai", volumes * values, grad)
        g1 = np.einsum("b,abi->ai", volumes, grad)
        return (g - interp[:, None] * g1) / s0[:, None]
    if name == "shepard":
        return _complex_step_gradient(_shepard_value, targets, positions, volumes, values,
                                      kernel, h, dim)  # fmt: skip
    if name == "rk1":
        return _complex_step_gradient(_rk1_value, targets, positions, volumes, values,
                                      kernel, h, dim)  # fmt: skip
    x, r, w, grad = _pairs(targets, positions, kernel, h, dim)
    a_val = values[:n_targets, None]
    if name == "standard":
        weights = volumes * values
    elif name == "difference":
        weights = volumes * (values[None, :] - a_val)
    elif name == "symmetric":
        weights = volumes * (values[None, :] + a_val)
    elif name == "corrected":
        diff = np.einsum("ab,abi->ai", volumes * (values[None, :] - a_val), grad)
        matrix = reference_matrices("corrected", positions, n_targets, volumes, kernel, h)
        return np.linalg.solve(matrix, diff[..., None])[..., 0]
    else:
        raise ValueError(name)
    return np.einsum("ab,abi->ai", np.broadcast_to(weights, r.shape), grad)


def reference_matrices(name, positions, n_targets, volumes, kernel, h):
    r"""Per-target matrices that ``corrected`` and ``rk1`` invert, (n_targets, d, d).

    ``corrected``: :math:`M_a = \sum_b V_b \nabla W_{ab} \otimes (\mathbf x_b - \mathbf x_a)`;
    ``rk1``: the second moment :math:`m_{2,a} = \sum_b V_b W_{ab}\,\mathbf x \otimes \mathbf x`.
    """
    dim = positions.shape[1]
    x, r, w, grad = _pairs(positions[:n_targets], positions, kernel, h, dim)
    if name == "corrected":
        return np.einsum("b,abi,abj->aij", volumes, grad, -x)
    if name == "rk1":
        return np.einsum("ab,abi,abj->aij", volumes * w, x, x)
    raise ValueError(name)


def reference_laplacian(name, positions, n_targets, volumes, values, kernel, h):
    """Laplacian estimate ``name`` (``brookshaw`` or ``corrected``)."""
    dim = positions.shape[1]
    targets = positions[:n_targets]
    x, r, w, grad = _pairs(targets, positions, kernel, h, dim)
    a_val = values[:n_targets, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        psi = np.where(r > 0, 2.0 * np.sum(x * grad, axis=2) / r**2, 0.0)
    if name == "brookshaw":
        return np.sum(volumes * (a_val - values[None, :]) * psi, axis=1)
    if name != "corrected":
        raise ValueError(name)
    y = -x
    pairs = [(k, l) for k in range(dim) for l in range(k, dim)]
    with np.errstate(invalid="ignore", divide="ignore"):
        rr = np.where(r > 0, r, np.inf)
    weight = np.stack([psi * x[..., k] * x[..., l] / rr**2 for k, l in pairs], axis=-1)
    mono = np.stack([(0.5 if k == l else 1.0) * y[..., k] * y[..., l] for k, l in pairs], axis=-1)
    gcorr = reference_gradient("corrected", positions, n_targets, volumes, values, kernel, h)
    lap = np.empty(n_targets)
    for a in range(n_targets):
        v = volumes
        matrix = np.einsum("b,bi,bj->ij", v, grad[a], y[a])
        q_mat = np.einsum("b,bn,bi->in", v, mono[a], grad[a])  # d x ns
        pk = np.einsum("b,bm,bi->mi", v, weight[a], y[a])  # ns x d
        rk = np.einsum("b,bm,bn->mn", v, weight[a], mono[a])
        ek = np.einsum("b,bm->m", v * (values - values[a]), weight[a])
        tensor = rk - pk @ np.linalg.solve(matrix, q_mat)
        hess = np.linalg.solve(tensor, ek - pk @ gcorr[a])
        lap[a] = sum(hess[m] for m, (k, l) in enumerate(pairs) if k == l)
    return lap
