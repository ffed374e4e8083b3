"""Scenes: the kinds of particle set a case can be evaluated on, registered by name.

A scene turns a case's parameters into a geometry (box, periodicity, sizes, the
wave vector that fits it) and, on a :class:`sphstudy.parallel.domain.Domain`, into the
owned particles and their ghosts (a :class:`sphstudy.particles.case.ParticleSet`: positions,
an h per particle, nominal volumes, global ids, targets and measured regions).
Everything else — neighbour search, estimators, norms, the runner, the store, the
reducer — works on those and never names a scene.  Adding a scene is one module
in this package with one :class:`Scene` subclass and one line in ``SCENES``
(``docs/scenes.md`` walks through ``free_surface`` as the example).

The spec layer imports every scene module to read its keys, so a scene module imports
at its top only what the spec layer may load (numpy, :mod:`sphstudy.core.boxes`,
:mod:`sphstudy.core.kernels`, :mod:`sphstudy.dynamics.relaxation`); the numba-compiled
particle builders (:mod:`sphstudy.particles.case`, :mod:`sphstudy.core.lattice`), mpi4py and
h5py are imported inside the functions that need them (``tests/test_spec.py`` checks that
a spec parse loads no numba, scipy or MPI).
"""

from __future__ import annotations

from typing import ClassVar

from sphstudy.core.boxes import size_box

__all__ = ["Scene", "DerivedGeometry", "lattice_box", "SCENES", "get_scene", "scene_of",
           "available_scenes", "DEFAULT_SCENE", "LATTICE_AXES", "SCENE_AXES"]

DEFAULT_SCENE = "lattice"
# The grid axes a scene may read; a scene that fixes an axis itself (a file fixes its
# spacing and disorder) drops it from its cases' parameters.
LATTICE_AXES = ("dx_over_h", "h_over_lambda", "sigma_over_dx", "seed")
# Every grid axis that belongs to some scene; an axis a scene does not read is dropped from
# its cases (``grading`` is read by the graded scene alone).
SCENE_AXES = LATTICE_AXES + ("grading",)


def lattice_box(params: dict, kappa: float, max_particles: int):
    """The periodic lattice box of a case's Δx/h, h/λ and direction, sized for support κ.

    :func:`sphstudy.core.boxes.size_box` of the case's parameters: the box of the lattice scene,
    and the base box of every scene built on it (glass, graded, free surface).
    """
    return size_box(params["dim"], params["dx_over_h"], params["h_over_lambda"], kappa,
                    params["direction"], max_particles=max_particles)  # fmt: skip


class DerivedGeometry:
    """A scene's geometry built on a base box (``self.base``): every attribute it does not
    define is the base's (dim, n, dx, h, dx_over_h, h_over_lambda, wave_vector, …)."""

    def __getattr__(self, name):
        if name == "base":  # not yet set (a copy being made): no recursion
            raise AttributeError(name)
        return getattr(self.base, name)


class Scene:
    """One kind of particle set (subclass it; see the module docstring).

    Class attributes
    ----------------
    name : str
        The value of the ``scene`` axis.
    keys : dict
        The scene's own TOML keys (``[scene.<name>]`` in a spec): key →
        ``(type, default, (check, allowed text), description)``; a default of
        None makes the key required.
    axes : tuple
        The grid axes the scene reads (others are dropped from its cases).
    fields : tuple
        Test functions valid on it.
    sampling : bool
        Whether ``targets = N`` (sampled evaluation) is available.
    varies_h : bool
        Whether its particles may carry a smoothing length each (the passes of an h
        per particle are then loaded before the first case).
    dynamic : bool
        A run rather than a particle set (the shock tube): the runner hands each of its
        groups to :meth:`run_group` and asks :meth:`cost_seconds` and :meth:`warm_up` of it.
    metrics : tuple or None
        The metrics every stored case of the scene holds (None: the static estimates',
        :data:`sphstudy.campaign.schema.REQUIRED_METRICS`).
    """

    name: ClassVar[str] = ""
    keys: ClassVar[dict] = {}
    axes: ClassVar[tuple] = LATTICE_AXES
    fields: ClassVar[tuple] = ("sine", "sine_product")
    sampling: ClassVar[bool] = False
    varies_h: ClassVar[bool] = False  # whether its particles may carry an h each
    dynamic: ClassVar[bool] = False
    metrics: ClassVar[tuple | None] = None

    def __init__(self, params: dict):
        self.params = params

    def check(self) -> None:
        """Refuse, before any work, a case that cannot run (raise ValueError); default: none."""

    def geometry(self, kappa: float, max_particles: int):
        """The case's geometry for a kernel support of ``kappa`` h (raise ValueError if impossible).

        The result has at least ``dim``, ``n_particles``, ``h`` (the nominal smoothing
        length), ``dx`` (the mean spacing), ``box_lengths``, ``periodic``, ``planes``
        (the most ranks each axis may take), ``wave_vector`` and ``as_dict()``.
        """
        raise NotImplementedError

    def identity(self, geom) -> tuple:
        """What, beside kernels, volume rule and precision, makes this particle set."""
        raise NotImplementedError

    def build(self, geom, domain, dtype):
        """The rank's particles with their ghosts (:class:`sphstudy.particles.case.ParticleSet`)."""
        raise NotImplementedError

    def stale(self, geom, recorded: dict) -> str | None:
        """Why a finished case's recorded ``geometry`` no longer describes this scene's input
        (a snapshot rewritten since), so resuming must recompute it; None: it still does."""
        return None

    def exact_lattice(self) -> bool:
        """Whether the perfect-lattice closed forms of :mod:`sphstudy.core.theory` hold here."""
        return False

    # a dynamic scene's (see ``dynamic``)
    def run_group(self, geom, cases, comm, grid=None) -> list:
        """Run the cases of one group on ``comm``: a journal record per case."""
        raise NotImplementedError

    def cost_seconds(self, geom) -> float:
        """The cost model's seconds of one case (the planner and the ETA weigh them)."""
        raise NotImplementedError

    @classmethod
    def warm_up(cls, kernels) -> None:
        """Load the compiled code of a run before the first case is timed."""

    def halo_fraction(self, geom, kappa: float) -> float:
        """Particles built per owned particle (ghosts included), for the cost model."""
        ghost = 2.0 * kappa * geom.h
        out = 1.0
        for length, wraps in zip(geom.box_lengths, geom.periodic, strict=True):
            out *= (length + ghost) / length if wraps else 1.0
        return out


def _registry() -> dict:
    # a genuine cycle: each scene module imports Scene from this package, so they are
    # imported here, once Scene is defined (the package's own import runs this below)
    from sphstudy.scenes.cavity import CavityScene
    from sphstudy.scenes.file import FileScene
    from sphstudy.scenes.free_surface import FreeSurfaceScene
    from sphstudy.scenes.glass import GlassScene
    from sphstudy.scenes.graded import GradedScene
    from sphstudy.scenes.lattice import LatticeScene
    from sphstudy.scenes.poiseuille import PoiseuilleScene
    from sphstudy.scenes.tube import TubeScene
    from sphstudy.scenes.vortex import VortexScene

    return {cls.name: cls for cls in (LatticeScene, FreeSurfaceScene, FileScene, GradedScene,
                                      GlassScene, TubeScene, VortexScene, PoiseuilleScene,
                                      CavityScene)}


SCENES = _registry()


def available_scenes() -> list:
    return list(SCENES)


def get_scene(name: str) -> type:
    """The scene class registered as ``name``."""
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; allowed: {available_scenes()}") from None


def scene_of(params: dict) -> Scene:
    """The scene of a case (a case without a ``scene`` parameter is on the lattice)."""
    return get_scene(params.get("scene", DEFAULT_SCENE))(params)
