r"""The estimator registry: every fact about an estimator that code outside its pass needs.

One entry per estimator, plain data (no numerics, so the spec layer reads names
from here).  An entry names the sums it ``needs`` (groups of :data:`SUMS`, or its own
``sums``) and its ``finish`` function; every pass — the general one, the one for an h
per particle and those specialised at one h (:mod:`sphstudy.core.general`,
:mod:`sphstudy.core.passes`) — is generated from these declarations, and the
contract (:mod:`sphstudy.core.contract`) lays the sums out.  Everything else —
which matrix's condition a case records, what it falls back to, which perfect-lattice
closed form :mod:`sphstudy.core.theory` has for it, its cost class in the planner, the
polynomial degree it reproduces (the tests' consistency property) — is read from
here too.  Adding an estimator is an entry here, with its sums if no group holds them,
and its finishing function (:mod:`sphstudy.core.finishing`).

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

__all__ = ["Sum", "PAIR_SYMBOLS", "SUMS", "Estimator", "GRADIENTS", "LAPLACIANS",
           "GRADIENT_ESTIMATORS",
           "LAPLACIAN_ESTIMATORS", "CONDITIONED", "FALLBACK_BITS", "cost_class", "H_FORMS",
           "H_RULES", "NEEDS_ADAPTIVE", "FIXED_H_GRADIENTS", "ADAPTIVE_FIRST_CAP", "register",
           "sum_groups", "needs_of"]

# the order is the passes' form code (operators indexes by it)
H_FORMS = ("gather", "scatter", "mean_h", "mean_kernel")
H_RULES = ("scene", "adaptive")
# an adaptive solve first caps h at this multiple of the scene's largest h (and grows the cap
# where a root lies beyond it): the halo it needs, κ times the cap, must fit in half the box
ADAPTIVE_FIRST_CAP = 1.3


@dataclass(frozen=True)
class Sum:
    r"""One sum a pass accumulates per target a and kernel: :math:`\sum_b` ``term``.

    Attributes
    ----------
    name : str
        Its slot in a kernel's scratch row (:func:`sphstudy.core.contract.layout`).
    index : str
        Its free indices, in the row-major order of its slot: ``i``, ``j``, ``g`` run
        over the d axes, ``m``, ``n`` over the d(d+1)/2 independent entries of a
        symmetric tensor (the pairs of :func:`sphstudy.core.contract.sym_pairs`).
    term : str
        The per-pair term: a product (Python syntax, parentheses where the order of
        the multiplications matters to its rounding) of the :data:`PAIR_SYMBOLS`
        and constants; a leading ``-`` subtracts it.
    symmetric : bool
        The sum is symmetric in its axis indices: a specialised pass sums each
        independent entry once and copies it to the others.
    meaning : str
        What it is, for the docs.
    """

    name: str
    index: str
    term: str
    symmetric: bool = False
    meaning: str = ""


# The symbols a term may read, for the pair (a, b) seen from the target a, with
# x = x_a − x_b (DESIGN.md's notation).  Every pass provides them under these names; the
# pass for an h per particle (pair-symmetric: it adds each pair to both sides) provides
# those it evaluates on each side, :data:`sphstudy.core.general.PAIR_SYMMETRIC_SYMBOLS`.
PAIR_SYMBOLS = {
    "v": "V_b, the neighbour's volume (for this kernel)",
    "b": "A_b, the field at the neighbour",
    "a": "A_a, the field at the target",
    "dab": "A_b − A_a",
    "w": "W_ab",
    "sc": "h^-(d+1) σ w'(q) / r, so that ∇_a W_ab = sc x (0 at r = 0)",
    "x[i]": "component i of x = x_a − x_b",
    "kv[m]": "x_p x_l / r² of the symmetric pair m = (p, l) (0 at r = 0)",
    "mu[m]": "x_p x_l of the pair m, halved where p = l",
    "dwdh": "∂W_ab/∂h_a = −(d W + q σ h^-d w'(q)) / h_a (the gather form)",
}

# The sum groups an estimator names in ``needs``, in the order of the scratch row (and of
# the need bits: a group's index among those after ``basic`` is its bit).  ``basic`` is
# summed by every pass.  Written as the specialised passes associate their products.
SUMS = {
    "basic": (Sum("G", "i", "v * sc * b * x[i]", meaning=r"\sum V_b A_b \nabla W_{ab}"),
              Sum("G1", "i", "v * sc * x[i]", meaning=r"\sum V_b \nabla W_{ab}")),
    "shepard": (Sum("S0", "", "v * w", meaning=r"\sum V_b W_{ab} (Shepard's sum, rk1's m_0)"),
                Sum("F0", "", "v * w * b", meaning=r"\sum V_b A_b W_{ab}")),
    "matrix": (Sum("M", "ij", "-v * sc * (x[i] * x[j])", symmetric=True,
                   meaning=r"\sum V_b \nabla W_{ab} \otimes (\mathbf x_b - \mathbf x_a)"),),
    "rk": (Sum("m1", "i", "v * w * x[i]", meaning=r"\sum V_b \mathbf x W_{ab}"),
           Sum("m2", "ij", "v * w * (x[i] * x[j])", symmetric=True,
               meaning=r"\sum V_b \mathbf x \otimes \mathbf x W_{ab}"),
           Sum("T", "ijg", "v * sc * (x[i] * x[j] * x[g])", symmetric=True,
               meaning=r"\sum V_b \mathbf x \otimes \mathbf x \otimes \nabla W_{ab}"),
           Sum("F1", "i", "v * w * b * x[i]", meaning=r"\sum V_b A_b \mathbf x W_{ab}"),
           Sum("H", "ij", "v * sc * b * (x[i] * x[j])", symmetric=True,
               meaning=r"\sum V_b A_b \mathbf x \otimes \nabla W_{ab}")),
    # Brookshaw's Σ V (A_a − A_b) ψ, ψ = 2 w'/r / r = 2 sc
    "lap_b": (Sum("B", "", "-2.0 * v * sc * dab", meaning=r"\sum V_b (A_a - A_b) 2 W'_{ab}/r"),),
    # the corrected Laplacian's, with the Brookshaw weight tensor K_m = 2 sc kv_m
    "lap_c": (Sum("EK", "m", "v * dab * (2.0 * sc * kv[m])",
                  meaning=r"\sum V_b (A_b - A_a) K_{ab,m}"),
              Sum("PK", "mi", "-v * x[i] * (2.0 * sc * kv[m])",
                  meaning=r"-\sum V_b x_i K_{ab,m}"),
              Sum("RK", "mn", "v * (2.0 * sc * kv[m]) * mu[n]",
                  meaning=r"\sum V_b K_{ab,m} \mu_n"),
              Sum("Q", "mi", "v * sc * mu[m] * x[i]", meaning=r"\sum V_b \mu_m \nabla_i W_{ab}")),
    "dwdh": (Sum("DH", "", "v * b * dwdh", meaning=r"\sum V_b A_b \partial W_{ab}/\partial h_a"),),
}  # fmt: skip


@dataclass(frozen=True)
class Estimator:
    """One estimator (see the module docstring for the sum names).

    Attributes
    ----------
    name : str
    needs : tuple of str
        The sum groups it reads (names in :data:`SUMS`; ``basic`` is always summed).
    finish : str
        ``"module:function"`` of its finishing function, which turns a target's sums
        into its estimate (:mod:`sphstudy.core.finishing` gives the call signature).
    sums : tuple of Sum
        Sums of its own that no group of :data:`SUMS` holds: a group named after it,
        added to its needs.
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
    finish: str
    sums: tuple = ()
    inverts: tuple = ()
    fallback: str | None = None
    records: tuple = ()
    lattice_form: dict | None = None
    cost: str = "basic"
    reproduces: int = -1
    reference: str = ""


_FINISH = "sphstudy.core.finishing:"

# the order is the passes' output slot order (out_grad[k, index of the name])
GRADIENTS = {e.name: e for e in (
    Estimator("standard", ("basic",), _FINISH + "standard",
              lattice_form={"nominal": "standard", "summation": "shepard"},
              reference="Monaghan 1992 (the seed's form)"),
    Estimator("difference", ("basic",), _FINISH + "difference",
              lattice_form={"nominal": "standard", "summation": "shepard"}, reproduces=0,
              reference="Monaghan 1992, eq. (2.10)"),
    Estimator("symmetric", ("basic",), _FINISH + "symmetric",
              lattice_form={"nominal": "standard", "summation": "shepard"},
              reference="the conservative '+' form of the momentum equation"),
    Estimator("shepard", ("basic", "shepard"), _FINISH + "shepard", records=("shepard",),
              lattice_form={"nominal": "shepard", "summation": "shepard"}, cost="corrected",
              reproduces=0, reference="Shepard 1968; Randles & Libersky 1996"),
    Estimator("corrected", ("basic", "matrix"), _FINISH + "corrected", inverts=("corrected",),
              fallback="difference", records=("corrected",),
              lattice_form={"nominal": "corrected", "summation": "corrected"},
              cost="corrected", reproduces=1,
              reference="Bonet & Lok 1999; Randles & Libersky 1996"),
    Estimator("rk1", ("basic", "shepard", "matrix", "rk"), _FINISH + "rk1", inverts=("rk1",),
              fallback="shepard", records=("rk1", "shepard"), cost="rk1", reproduces=1,
              reference="Liu et al. 1995; Frontiere, Raskin & Owen 2017"),
    # the gradient of the standard interpolant with h = h(x) from the density constraint:
    # Σ V_b A_b [∇W_ab + ∂W_ab/∂h_a ∇h_a], ∇h_a = −h_a ∇ρ_a / (d ρ_a Ω_a); for A = ρ it is
    # Price 2012's (1/Ω_a) Σ m_b ∇W_ab(h_a).  Gather form, adaptive h only.
    Estimator("standard_gradh", ("basic", "dwdh"), _FINISH + "standard_gradh",
              reference="Springel & Hernquist 2002; Price 2012, eqs. 29-30"),
)}  # fmt: skip


LAPLACIANS = {e.name: e for e in (
    Estimator("brookshaw", ("lap_b",), _FINISH + "brookshaw", reference="Brookshaw 1985"),
    # it fits through the corrected gradient, so the gradient's matrix is inverted too, and
    # falls back to Brookshaw's sum
    Estimator("corrected", ("matrix", "lap_b", "lap_c"), _FINISH + "laplacian_corrected",
              inverts=("corrected", "laplacian_corrected"), fallback="brookshaw",
              reproduces=2, reference="after Fatehi & Manzari 2011"),
)}  # fmt: skip


def _derive() -> None:
    """The names every reader takes from the registry, derived from its two tables."""
    global GRADIENT_ESTIMATORS, LAPLACIAN_ESTIMATORS, NEEDS_ADAPTIVE, FIXED_H_GRADIENTS
    global CONDITIONED, FALLBACK_BITS
    GRADIENT_ESTIMATORS = tuple(GRADIENTS)
    LAPLACIAN_ESTIMATORS = tuple(LAPLACIANS)
    # estimators defined only where h comes from the density (they need its Ω and ∇h), and
    # all the others, which run on any particle set (the passes' default)
    NEEDS_ADAPTIVE = tuple(e for e, entry in GRADIENTS.items() if "dwdh" in entry.needs)
    FIXED_H_GRADIENTS = tuple(e for e in GRADIENT_ESTIMATORS if e not in NEEDS_ADAPTIVE)
    # the matrices whose condition is recorded, in the order they are first inverted (the
    # row of out_cond), and the bit a fallback of each sets in a particle's flags
    CONDITIONED = tuple(dict.fromkeys(m for entry in (*GRADIENTS.values(), *LAPLACIANS.values())
                                      for m in entry.inverts))  # fmt: skip
    FALLBACK_BITS = {name: 1 << i for i, name in enumerate(CONDITIONED)}


_derive()


def register(entry: Estimator, kind: str = "gradient") -> None:
    """Add an estimator to the registry (``kind``: ``gradient`` or ``laplacian``), after
    the built-in ones.

    The names derived from the registry are module constants that other modules copy when
    they are imported, so an estimator registered at run time must be registered before
    anything but this module is imported (a plugin, or a test's fresh process); every pass
    is generated from the registry as it is then.
    """
    table = {"gradient": GRADIENTS, "laplacian": LAPLACIANS}[kind]
    if entry.name in table:
        raise ValueError(f"{kind} estimator {entry.name!r} is registered already")
    table[entry.name] = entry
    _derive()


def cost_class(estimators) -> str:
    """The planner's cost class of a pass that runs ``estimators`` (the dearest of them)."""
    classes = {GRADIENTS[e].cost for e in estimators}
    return next((c for c in ("rk1", "corrected") if c in classes), "basic")


def sum_groups() -> dict:
    """Every sum group a pass can accumulate, in scratch-row order: :data:`SUMS`, then each
    estimator's own ``sums`` under its name."""
    groups = dict(SUMS)
    for entry in (*GRADIENTS.values(), *LAPLACIANS.values()):
        if entry.sums:
            groups[entry.name] = tuple(entry.sums)
    return groups


def needs_of(entry: Estimator) -> tuple:
    """The sum groups ``entry`` reads, ``basic`` first (every pass sums it), its own last."""
    own = (entry.name,) if entry.sums else ()
    return tuple(dict.fromkeys(("basic", *entry.needs, *own)))
