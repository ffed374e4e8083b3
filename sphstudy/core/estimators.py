r"""The estimator registry: every fact about an estimator that code outside its pass needs.

One entry per estimator, plain data (no numerics, so the spec layer reads names
from here).  Every pass accumulates the sums an entry ``needs`` (their bits and
scratch slots: :mod:`sphstudy.core.contract`) and the contract's finishing step
finishes it; everything else — which
matrix's condition a case records, what it falls back to, which perfect-lattice
closed form :mod:`sphstudy.core.theory` has for it, its cost class in the planner, the
polynomial degree it reproduces (the tests' consistency property) — is read from
here.  Adding an estimator is an entry here plus its per-pair sums in the passes
(:mod:`sphstudy.core.operators`, :mod:`sphstudy.core.passes`) and its finishing block
(:func:`sphstudy.core.contract.finish_target`).

============  ==========================  ========================================
sum name      what the pass accumulates   used by
============  ==========================  ========================================
``basic``     Σ V A ∇W, Σ V ∇W            every gradient
``shepard``   Σ V W, Σ V A W              ``shepard``, ``rk1``
``matrix``    Σ V ∇W ⊗ (x_b − x_a)        ``corrected``, the corrected Laplacian
``rk``        moments of W up to 2nd      ``rk1``
``lap_b``     Brookshaw's sum             ``brookshaw``
``lap_c``     the Hessian system          the corrected Laplacian
``dwdh``      Σ V A ∂W/∂h                 ``standard_gradh``
============  ==========================  ========================================

Where h varies, the kernel of a pair is one of the ``H_FORMS`` (the ``h_form`` axis),
the same for every sum of the pass; with one h for all they coincide, bit for bit:

===============  ===========================================================
``gather``       :math:`W(\mathbf x_{ab}, h_a)` (the target's h; the default)
``scatter``      :math:`W(\mathbf x_{ab}, h_b)` (the neighbour's h)
``mean_h``       :math:`W(\mathbf x_{ab}, h_{ab})`, :math:`h_{ab} = (h_a + h_b)/2`
``mean_kernel``  :math:`\tfrac12[W(\mathbf x_{ab}, h_a) + W(\mathbf x_{ab}, h_b)]`
===============  ===========================================================

(Hernquist & Katz 1989 for the symmetrised forms; Price 2012, §2.5, for their
properties.)  ``H_RULES`` are the smoothing-length rules of the ``h_rule`` axis:
``scene`` takes the scene's own h (η times the local spacing, or a snapshot's h),
``adaptive`` solves :math:`h_a = \eta\,(m_a/\rho_a)^{1/d}` with
:math:`\rho_a = \sum_b m_b W(r_{ab}, h_a)` per particle (:mod:`sphstudy.core.smoothing`).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Estimator", "GRADIENTS", "LAPLACIANS", "GRADIENT_ESTIMATORS",
           "LAPLACIAN_ESTIMATORS", "CONDITIONED", "FALLBACK_BITS", "cost_class", "H_FORMS",
           "H_RULES", "NEEDS_ADAPTIVE", "FIXED_H_GRADIENTS", "ADAPTIVE_FIRST_CAP"]

# the order is the passes' form code (operators indexes by it)
H_FORMS = ("gather", "scatter", "mean_h", "mean_kernel")
H_RULES = ("scene", "adaptive")
# an adaptive solve first caps h at this multiple of the scene's largest h (and grows the cap
# where a root lies beyond it): the halo it needs, κ times the cap, must fit in half the box
ADAPTIVE_FIRST_CAP = 1.3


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
        Volume rule → the perfect-lattice closed form of :mod:`sphstudy.core.theory` that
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


# the order is the passes' output slot order (sphstudy.core.contract's GRAD_* read it)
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
    # the gradient of the standard interpolant with h = h(x) from the density constraint:
    # Σ V_b A_b [∇W_ab + ∂W_ab/∂h_a ∇h_a], ∇h_a = −h_a ∇ρ_a / (d ρ_a Ω_a); for A = ρ it is
    # Price 2012's (1/Ω_a) Σ m_b ∇W_ab(h_a).  Gather form, adaptive h only.
    Estimator("standard_gradh", ("basic", "dwdh"),
              reference="Springel & Hernquist 2002; Price 2012, eqs. 29-30"),
)}  # fmt: skip


LAPLACIANS = {e.name: e for e in (
    Estimator("brookshaw", ("lap_b",), reference="Brookshaw 1985"),
    # it fits through the corrected gradient, so the gradient's matrix is inverted too
    Estimator("corrected", ("matrix", "lap_c"), inverts=("corrected", "laplacian_corrected"),
              fallback="brookshaw", reproduces=2, reference="after Fatehi & Manzari 2011"),
)}  # fmt: skip

GRADIENT_ESTIMATORS = tuple(GRADIENTS)
LAPLACIAN_ESTIMATORS = tuple(LAPLACIANS)
# estimators defined only where h comes from the density (they need its Ω and ∇h), and all
# the others, which run on any particle set (the passes' default)
NEEDS_ADAPTIVE = ("standard_gradh",)
FIXED_H_GRADIENTS = tuple(e for e in GRADIENT_ESTIMATORS if e not in NEEDS_ADAPTIVE)
# the matrices whose condition is recorded, in the pass's order (slot = index), and the bit
# a fallback of each sets in a particle's flags
CONDITIONED = ("corrected", "rk1", "laplacian_corrected")
FALLBACK_BITS = {name: 1 << i for i, name in enumerate(CONDITIONED)}


def cost_class(estimators) -> str:
    """The planner's cost class of a pass that runs ``estimators`` (the dearest of them)."""
    classes = {GRADIENTS[e].cost for e in estimators}
    return next((c for c in ("rk1", "corrected") if c in classes), "basic")
