r"""Every named quantity of a result, declared once: campaign axes, metrics, table columns.

A :class:`Quantity` says what a name is — its unit, what it means, its labels in text,
LaTeX tables and figures, its column in a result file's ``/table``, and, for an axis,
its type and its value where a spec leaves it out.  The spec (axis types and defaults),
the store (``/table``, the metrics every case must hold), the record flattening, the
reducer (axes, refinement axes, reduction metrics), the tables and the figures all read
it, so adding a metric is its function and one entry here (plus tests).

Units follow the store's convention: a gradient's error is divided by :math:`A_0|\mathbf
k|` (``A₀|k|``), a Laplacian's by :math:`A_0|\mathbf k|^2`, ratios are ``1``.

:data:`QUANTITIES` is in ``/table`` column order (a file's layout), then the quantities
that are not table columns; :data:`AXES` is in the reducer's order, which orders its
series columns.
"""

from __future__ import annotations

from dataclasses import dataclass

from sphstudy.scenes import DEFAULT_SCENE

__all__ = ["Quantity", "QUANTITIES", "BY_NAME", "AXES", "AXIS_DEFAULTS", "AXIS_LABELS",
           "REFINEMENT_AXES", "NUMERIC_AXES", "METRICS", "REQUIRED_METRICS", "TABLE_COLUMNS",
           "TABLE_SOURCES", "register", "unregister", "text_label", "tex_label",
           "plot_label"]  # fmt: skip

_GRADIENT_SCALE = r"$(A_0|\mathbf{k}|)$"


@dataclass(frozen=True)
class Quantity:
    """One named quantity of a campaign's results.

    Attributes
    ----------
    name : str
        The key in a case's parameters or metrics, and its ``/table`` column.
    column : str or None
        The HDF5 type of its ``/table`` column (``"f8"``, ``"i8"``, ``"S<bytes>"``);
        None: not a table column.
    unit, description : str
        As the table's ``units`` and ``descriptions`` attributes give them.
    text, tex, plot : str
        Labels in Markdown tables and messages, in LaTeX tables (and an axis's on
        figures), and a metric's on a figure's axis (with the normalisation its values
        carry); empty: the name.
    axis : bool
        A campaign grid axis (``[grid]``, ``--where``, ``--by``).
    kind : type
        An axis's value type.
    default : object
        An axis's value where a spec does not set it (None: it must be given).
    numeric : bool
        An axis whose ``--where`` values are numbers.
    metric : bool
        A reduction metric (``--metric``) that every campaign case may hold.
    required : bool
        A metric every stored case must hold (a file without it is damaged).
    source : str
        Where its ``/table`` value comes from in a flattened case row
        (:func:`sphstudy.campaign.rows.flatten`): ``row`` (the row's own key),
        ``metrics``, ``geometry``, or ``derived`` (computed by the store from others).
    """

    name: str
    column: str | None
    unit: str = ""
    description: str = ""
    text: str = ""
    tex: str = ""
    plot: str = ""
    axis: bool = False
    kind: type = str
    default: object = None
    numeric: bool = False
    metric: bool = False
    required: bool = False
    source: str = "row"


def _axis(name, column, description, *, kind=str, default=None, text="", tex="", unit="",
          numeric=False, source="row") -> Quantity:
    return Quantity(name, column, unit, description, text=text, tex=tex, axis=True,
                    kind=kind, default=default, numeric=numeric,
                    source=source)


def _metric(name, column, unit, description, text, tex, plot, required=True) -> Quantity:
    return Quantity(name, column, unit, description, text=text, tex=tex, plot=plot,
                    metric=True, required=required, source="metrics")


# Strings are UTF-8; every axis of a campaign grid and every status column is in /table,
# so a reader of the table alone cannot average nominal with summation volumes, or
# flagged with clean cases, by accident.
QUANTITIES = (
    Quantity("case_id", "S16", "", "case identifier: SHA-256 of the case's parameters, 16 "
             "hex digits"),
    Quantity("name", "S160", "", "readable case name"),
    Quantity("status", "S12", "", "ok | fallback | non-finite | no-neighbours | failed (a "
             "run that could not finish; see reason)"),
    Quantity("reason", "S120", "", "why a case is flagged; empty when ok"),
    _axis("scene", "S24", "particle set (lattice, glass, free_surface, file, …)",
          default=DEFAULT_SCENE),
    Quantity("dim", "i8", "", "spatial dimension d"),
    _axis("kernel", "S24", "kernel name", default="cubic"),
    Quantity("kappa", "f8", "h", "the kernel's support radius κ, in units of h",
             source="geometry"),
    _axis("estimator", "S16", "gradient estimator", default="standard"),
    _axis("volume", "S12", "particle volumes: nominal (Δx^d) or summation (1/Σ W)",
          default="nominal"),
    Quantity("precision", "S8", "", "floating-point precision of the evaluation"),
    Quantity("test_function", "S12", "", "analytic field: sine (plane wave) or product",
             source="derived"),
    _axis("dx_over_h", "f8", "Δx/h, particle spacing over smoothing length (realised where "
          "the scene fixes it)", kind=float, text="Δx/h", tex=r"$\Delta x/h$", unit="1",
          numeric=True),
    _axis("h_over_lambda", "f8", "h/λ realised (λ the test wave's wavelength; on a "
          "shock tube its unit length, h/λ = η Δx_L)", kind=float,
          text="h/λ", tex=r"$h/\lambda$", unit="1", numeric=True,
          source="derived"),
    Quantity("h_over_lambda_requested", "f8", "1", "h/λ as requested by the spec",
             source="derived"),
    _axis("sigma_over_dx", "f8", "disorder: Gaussian jitter σ/Δx (NaN: no such axis)",
          kind=float, text="σ/Δx", tex=r"$\sigma/\Delta x$", unit="1",
          numeric=True),
    _axis("seed", "i8", "disorder seed (-1: no seeded disorder)", kind=int, default=0,
          numeric=True),
    _axis("h_rule", "S16", "how h is set: scene, adaptive, …", default="scene",
          text="h rule"),
    _axis("h_form", "S16", "gather, scatter or symmetrised kernel", default="gather",
          text="h form"),
    _axis("grading", "f8", "graded scene's spacing amplitude a (NaN off that scene)",
          kind=float, default=0.0, text="a", unit="1", numeric=True),
    Quantity("n_particles", "i8", "", "particles in the box"),
    Quantity("pairs_per_particle", "f8", "", "mean neighbours within this kernel's support, "
             "self excluded", source="derived"),
    _metric("l2", "f8", "A₀|k|", "L2 gradient error √(Σ V|e|²/Σ V), relative to A₀|k|",
            "L2", r"$L_2$", r"$L_2$ error / " + _GRADIENT_SCALE),
    _metric("l2_relative", "f8", "1", "L2 error over the L2 norm of the exact gradient",
            "relative L2", r"rel.\ $L_2$", r"$L_2$ error / $L_2$ of exact $\nabla A$"),
    _metric("linf", "f8", "A₀|k|", "largest |e| over the targets, relative to A₀|k|",
            "L∞", r"$L_\infty$", r"$L_\infty$ error / " + _GRADIENT_SCALE),
    _metric("l2_smoothing", "f8", "A₀|k|", "L2 of the smoothing part of the error (lattice "
            "theory)", "smoothing L2", r"smoothing $L_2$",
            r"smoothing $L_2$ error / " + _GRADIENT_SCALE),
    _metric("l2_discretisation", "f8", "A₀|k|", "L2 of the discretisation part of the error",
            "discretisation L2", r"discr.\ $L_2$",
            r"discretisation $L_2$ error / " + _GRADIENT_SCALE),
    Quantity("fallbacks", "i8", "", "particles where a corrected estimator fell back "
             "(ill-conditioned)", source="metrics"),
    Quantity("nonfinite_values", "i8", "", "non-finite gradient components", source="metrics"),
    Quantity("cond_median", "f8", "1", "median condition number κ₁ of the inverted matrix "
             "(NaN: none)", source="metrics"),
    Quantity("cond_p99", "f8", "1", "99th percentile of κ₁", source="metrics"),
    Quantity("cond_max", "f8", "1", "largest κ₁", source="metrics"),
    Quantity("core_seconds", "f8", "s", "wall seconds × ranks of the case's pass (shared "
             "under fused timing, see cases_sharing)"),
    Quantity("cases_sharing", "i8", "", "cases sharing the timed pass (1: timed alone)"),
    # metrics of a case's record that are not /table columns
    _metric("conservation", None, "1", "|Σ V ĝ| / Σ V |ĝ|: how far the estimates' "
            "volume-weighted sum is from zero", "|Σ V ĝ| / Σ V |ĝ|", "", "", required=False),
    # a shock tube's run (scene tube, sphstudy.scenes.tube): state units are the spec's
    _metric("l1_rho", None, "ρ", "L1 density error against the exact Riemann solution on "
            "the window |x - 1| < 1/2 at the final time, volume-weighted", "L1 ρ",
            r"$L_1(\rho)$", r"$L_1$ density error", required=False),
    _metric("l1_v", None, "v", "L1 error of the velocity along the tube", "L1 v",
            r"$L_1(v)$", r"$L_1$ velocity error", required=False),
    _metric("l1_p", None, "P", "L1 pressure error", "L1 P", r"$L_1(P)$",
            r"$L_1$ pressure error", required=False),
    _metric("shock_position_error", None, "L", "shock position minus the exact one at the "
            "final time (signed; the tube's unit length L = 1)", "shock position",
            r"$x_s - x_s^{exact}$", "shock position error", required=False),
    _metric("shock_offset", None, "L", "|shock position error|", "shock offset",
            r"$|x_s - x_s^{exact}|$", "|shock position error|", required=False),
    _metric("shock_speed_error", None, "L/T", "shock position error over the final time",
            "shock speed", r"$\Delta S$", "shock speed error", required=False),
    _metric("energy_change", None, "1", "relative change of the total energy over the run",
            "energy change", r"$\Delta E/E$", "relative energy change", required=False),
    _metric("momentum_change", None, "1", "change of the total momentum over Σ m|v|",
            "momentum change", r"$\Delta P/\sum m|v|$", "momentum change", required=False),
    _metric("entropy_jump_error", None, "1", "entropy P/ρ^γ behind the shock over the exact "
            "one, minus 1", "entropy jump", r"$A/A_* - 1$", "entropy error behind the "
            "shock", required=False),
    # the Taylor-Green vortex's run (scene taylor_green, sphstudy.scenes.vortex), U = 1
    _metric("velocity_l2", None, "U e^(-8π²νt)", "RMS velocity error against the exact "
            "vortex at the final time, over the exact RMS speed", "velocity L2",
            r"$L_2(\mathbf v)$", r"velocity $L_2$ error / exact RMS speed", required=False),
    _metric("velocity_linf", None, "U e^(-8π²νt)", "largest velocity error over the exact "
            "amplitude", "velocity L∞", r"$L_\infty(\mathbf v)$",
            r"velocity $L_\infty$ error / exact amplitude", required=False),
    _metric("decay_rate", None, "1/T", "least-squares decay rate of the RMS speed (exact "
            "8π²ν)", "decay rate", r"decay rate", "decay rate of the RMS speed",
            required=False),
    _metric("decay_rate_error", None, "1", "decay rate over the exact 8π²ν, minus 1",
            "decay rate", r"$\gamma/\gamma_{exact} - 1$", "decay rate / exact − 1",
            required=False),
    # plane Poiseuille flow's run (scene poiseuille, sphstudy.scenes.poiseuille), U = 1 the
    # steady peak
    _metric("channel_l2", None, "U", "RMS velocity error against Morris's exact transient "
            "channel flow at the final time", "channel L2", r"$L_2(\mathbf v)$",
            r"velocity $L_2$ error / U", required=False),
    _metric("channel_linf", None, "U", "largest velocity error against the exact channel "
            "flow", "channel L∞", r"$L_\infty(\mathbf v)$", r"velocity $L_\infty$ error / U",
            required=False),
    _metric("flow_rate_error", None, "1", "mean fluid velocity over the exact mean, minus 1",
            "flow rate", r"$\bar u/\bar u_{exact} - 1$", "flow rate / exact − 1",
            required=False),
    # the lid-driven cavity's run (scene cavity, sphstudy.scenes.cavity), U = 1 the lid's speed
    _metric("ghia_u_max", None, "U", "largest deviation of the window-averaged u on x = 1/2 "
            "from Ghia, Ghia & Shin's Table I (15 interior points)", "Ghia u max",
            r"$\max|u - u_{Ghia}|$", "largest u deviation from Ghia / U", required=False),
    _metric("ghia_v_max", None, "U", "largest deviation of the window-averaged v on y = 1/2 "
            "from Ghia, Ghia & Shin's Table II (15 interior points)", "Ghia v max",
            r"$\max|v - v_{Ghia}|$", "largest v deviation from Ghia / U", required=False),
    _metric("ghia_rms", None, "U", "RMS deviation from Ghia's 30 interior centreline values",
            "Ghia RMS", r"RMS$(\mathbf v - \mathbf v_{Ghia})$", "RMS deviation from Ghia / U",
            required=False),
    _metric("steady", None, "1", "1 where the steady-state rule held by t_end, else 0",
            "steady", "steady", "steady state reached", required=False),
    _metric("kinetic_energy_final", None, "ρ₀U²L²", "Σ m v² of the fluid over ρ₀U²L², "
            "averaged over the last window", "kinetic energy", r"$\sum m v^2/\rho_0U^2L^2$",
            "normalised kinetic energy", required=False),
    Quantity("lattice_residual", None, "A₀|k|", "on a perfect lattice, L2 of the estimate "
             "minus its exact lattice value (theory.predict), particle by particle: the "
             "round-off floor of each form",
             plot=r"lattice residual $L_2$ / " + _GRADIENT_SCALE),
)  # fmt: skip

_AXIS_ORDER = ("scene", "kernel", "estimator", "volume", "dx_over_h", "h_over_lambda",
               "sigma_over_dx", "seed", "grading", "h_rule", "h_form")
REFINEMENT_AXES = ("h_over_lambda", "dx_over_h", "sigma_over_dx")  # --along's preference


def _derive() -> None:
    """The views every reader takes (as ``schema.NAME``, so a registered quantity shows)."""
    global BY_NAME, AXES, AXIS_DEFAULTS, AXIS_LABELS, NUMERIC_AXES, METRICS
    global REQUIRED_METRICS, TABLE_COLUMNS, TABLE_SOURCES
    BY_NAME = {q.name: q for q in QUANTITIES}
    AXES = tuple(BY_NAME[a] for a in _AXIS_ORDER)
    if {q.name for q in AXES} != {q.name for q in QUANTITIES if q.axis}:
        raise ValueError("every axis must have its place in the reducer's order (_AXIS_ORDER)")
    if not set(REFINEMENT_AXES) <= {q.name for q in AXES}:
        raise ValueError("REFINEMENT_AXES must name axes")
    AXIS_DEFAULTS = {q.name: q.default for q in AXES}
    AXIS_LABELS = {q.name: q.text or q.name for q in AXES}
    NUMERIC_AXES = tuple(q.name for q in AXES if q.numeric)
    METRICS = tuple(q.name for q in QUANTITIES if q.metric)
    REQUIRED_METRICS = tuple(q.name for q in QUANTITIES if q.required)
    # /table: (name, HDF5 type, unit, meaning), in column order
    TABLE_COLUMNS = tuple((q.name, q.column, q.unit, q.description) for q in QUANTITIES
                          if q.column is not None)  # fmt: skip
    TABLE_SOURCES = tuple((q.name, q.source) for q in QUANTITIES if q.column is not None)


def register(quantity: Quantity) -> None:
    """Add a quantity (a new metric's entry, a plug-in's column) after the shipped ones.

    Its ``/table`` column, if it has one, comes after the shipped columns, so files
    written before it keep their layout.  A name already declared is refused.
    """
    global QUANTITIES
    if quantity.name in BY_NAME:
        raise ValueError(f"quantity {quantity.name!r} is already declared")
    if quantity.axis:
        raise ValueError("a new axis needs its place in the reducer's order and a check in "
                         "the spec: declare it in QUANTITIES and _AXIS_ORDER")
    QUANTITIES = QUANTITIES + (quantity,)
    _derive()


def unregister(name: str) -> None:
    """Remove a quantity added by :func:`register` (a shipped one cannot be removed)."""
    global QUANTITIES
    if name in _SHIPPED:
        raise ValueError(f"quantity {name!r} is shipped with sphstudy and cannot be removed")
    QUANTITIES = tuple(q for q in QUANTITIES if q.name != name)
    _derive()


_SHIPPED = frozenset(q.name for q in QUANTITIES)
_derive()


def text_label(name: str) -> str:
    """The label of ``name`` in Markdown tables and messages (the name where it has none)."""
    q = BY_NAME.get(name)
    return (q.text or name) if q else name


def tex_label(name: str) -> str | None:
    """The LaTeX-table label of ``name``; None where it has none (the caller escapes it)."""
    q = BY_NAME.get(name)
    return q.tex if q and q.tex else None


def plot_label(name: str) -> str | None:
    """A figure's axis label of ``name`` with the normalisation its values carry, or None."""
    q = BY_NAME.get(name)
    return q.plot if q and q.plot else None
