r"""The estimator registry: every fact about an estimator that code outside its pass needs.

One entry per estimator, plain data (no numerics, so the spec layer reads names
from here).  The fused pass in :mod:`sphstudy.operators` accumulates the sums an
entry ``needs`` and finishes it with its own helper; everything else — which
matrix's condition a case records, what it falls back to, which perfect-lattice
closed form :mod:`sphstudy.theory` has for it, its cost class in the planner, the
polynomial degree it reproduces (the tests' consistency property) — is read from
here.  Adding an estimator is an entry here plus its accumulate/finish helpers.

============  ==========================  ========================================
sum name      what the pass accumulates   used by
============  ==========================  ========================================
``basic``     Σ V A ∇W, Σ V ∇W            every gradient
``shepard``   Σ V W, Σ V A W              ``shepard``, ``rk1``
``matrix``    Σ V ∇W ⊗ (x_b − x_a)        ``corrected``, the corrected Laplacian
``rk``        moments of W up to 2nd      ``rk1``
``lap_b``     Brookshaw's sum             ``brookshaw``
``lap_c``     the Hessian system          the corrected Laplacian
============  ==========================  ========================================
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Estimator", "GRADIENTS", "LAPLACIANS", "GRADIENT_ESTIMATORS",
           "LAPLACIAN_ESTIMATORS", "CONDITIONED", "FALLBACK_BITS", "cost_class"]


@dataclass(frozen=True)
class Estimator:
    """One estimator (see the module docstring for the sum names).

    Attributes
    ----------
    name : str
    needs : tuple of str
        The sums of the fused pass it reads.
    inverts : tuple of str
        The matrices it inverts (names of ``CONDITIONED``): their κ₁ is recorded, and
        the last one's fallback rule applies to it.
    fallback : str or None
        The estimate a particle takes when that matrix is ill-conditioned.
    records : tuple of str
        The conditioning entries a case of this estimator carries in its metrics.
    lattice_form : dict
        Volume rule → the perfect-lattice closed form of :mod:`sphstudy.theory` that
        equals it there (absent: no closed form, e.g. ``rk1``).
    cost : str
        Cost class of the planner (``basic``, ``corrected``, ``rk1``).
    reproduces : int
        Highest polynomial degree it differentiates exactly on any particle set
        (-1: not even constants).
    reference : str
        Where it comes from.
    """

    name: str
    needs: tuple
    inverts: tuple = ()
    fallback: str | None = None
    records: tuple = ()
    lattice_form: dict | None = None
    cost: str = "basic"
    reproduces: int = -1
    reference: str = ""


# the order is the fused pass's slot order (operators indexes its outputs by it)
GRADIENTS = {e.name: e for e in (
    Estimator("standard", ("basic",),
              lattice_form={"nominal": "standard", "summation": "shepard"},
              reference="Monaghan 1992 (the seed's form)"),
    Estimator("difference", ("basic",),
              lattice_form={"nominal": "standard", "summation": "shepard"}, reproduces=0,
              reference="Monaghan 1992, eq. (2.10)"),
    Estimator("symmetric", ("basic",),
              lattice_form={"nominal": "standard", "summation": "shepard"},
              reference="the conservative '+' form of the momentum equation"),
    Estimator("shepard", ("basic", "shepard"), records=("shepard",),
              lattice_form={"nominal": "shepard", "summation": "shepard"}, cost="corrected",
              reproduces=0, reference="Shepard 1968; Randles & Libersky 1996"),
    Estimator("corrected", ("basic", "matrix"), inverts=("corrected",), fallback="difference",
              records=("corrected",),
              lattice_form={"nominal": "corrected", "summation": "corrected"},
              cost="corrected", reproduces=1,
              reference="Bonet & Lok 1999; Randles & Libersky 1996"),
    Estimator("rk1", ("basic", "shepard", "matrix", "rk"), inverts=("rk1",), fallback="shepard",
              records=("rk1", "shepard"), cost="rk1", reproduces=1,
              reference="Liu et al. 1995; Frontiere, Raskin & Owen 2017"),
)}  # fmt: skip

LAPLACIANS = {e.name: e for e in (
    Estimator("brookshaw", ("lap_b",), reference="Brookshaw 1985"),
    # it fits through the corrected gradient, so the gradient's matrix is inverted too
    Estimator("corrected", ("matrix", "lap_c"), inverts=("corrected", "laplacian_corrected"),
              fallback="brookshaw", reproduces=2, reference="after Fatehi & Manzari 2011"),
)}  # fmt: skip

GRADIENT_ESTIMATORS = tuple(GRADIENTS)
LAPLACIAN_ESTIMATORS = tuple(LAPLACIANS)
# the matrices whose condition is recorded, in the pass's order (slot = index), and the bit
# a fallback of each sets in a particle's flags
CONDITIONED = ("corrected", "rk1", "laplacian_corrected")
FALLBACK_BITS = {name: 1 << i for i, name in enumerate(CONDITIONED)}


def cost_class(estimators) -> str:
    """The planner's cost class of a pass that runs ``estimators`` (the dearest of them)."""
    classes = {GRADIENTS[e].cost for e in estimators}
    return next((c for c in ("rk1", "corrected") if c in classes), "basic")
