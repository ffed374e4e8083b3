"""Parametrisations whose full product runs in `make test-all`, a cover of it in `make test`.

Each case of a parametrised numerical test may compile a pass of its own (a few seconds
each, from an empty cache), and the full products of kernels × dimensions × dtypes ×
estimator sets cost minutes.  The fast suite keeps a *cover*: every value of every axis
at least once (row i takes value i mod len of each axis), so no kernel, dimension, dtype
or estimator set goes untested by `make test`; the rest of the product is marked slow
and still runs in `make test-all`.
"""

from __future__ import annotations

import itertools

import pytest


def cover_then_product(*axes, ids=None):
    """``pytest.param`` of every combination of ``axes``; those outside the cover are slow.

    Parameters
    ----------
    *axes : sequences
        The values of each argument, as they would go to stacked ``parametrize`` calls.
    ids : callable, optional
        Maps one value to its id; the case's id joins its values' ids with ``-``.
    """
    sizes = [len(axis) for axis in axes]
    cover = {tuple(i % size for size in sizes) for i in range(max(sizes))}
    params = []
    for index in itertools.product(*(range(size) for size in sizes)):
        values = tuple(axis[i] for axis, i in zip(axes, index, strict=True))
        case_id = "-".join((ids or str)(v) for v in values)
        marks = () if index in cover else (pytest.mark.slow,)
        params.append(pytest.param(*values, id=case_id, marks=marks))
    return params
