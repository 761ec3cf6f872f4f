"""The controller interface: one kind of force controller of a KDM (paper §III–VI, SPEC §3).

A kind is a frozen dataclass (its parameters, registered as a JAX pytree: numeric
fields are leaves, the rest static) subclassing :class:`Controller`. It provides, per
grid point (:class:`Point`):

- :meth:`~Controller.admittance`: ``Y(s)``, the output admittance the sweep tests
  (``v = Y(s)(-w_e)``); its Hermitian part is what the atlas's frequency page plots;
- :meth:`~Controller.closed_forms`: Property 1's closed forms, i.e. the finite poles
  other than ``s = 0``, the residue at ``s = 0`` and the first Markov parameter
  ``lim s Y(s)`` (SPEC §4);
- :meth:`~Controller.passivity`: ``(index, ω at the min, passive, verified)`` on the
  sweep's ω grid, with its certified fast path where it has one, and
  :meth:`~Controller.passivity_reference`, the ``eigvalsh`` route the engine recomputes
  unverified points with;
- :meth:`~Controller.realisation`: ``(A, Bm, C)`` with ``Y(s) = C (sI - A)⁻¹ Bm``, from
  which :meth:`~Controller.passivity_exact` decides Property 1 without a grid and
  refines the index between grid points (:mod:`kdm_sweep.physics.exact_passivity`);
- :meth:`~Controller.state_matrix` and :meth:`~Controller.closed_loop` with the
  environment of SPEC §5 (docs/derivations.md); with :meth:`~Controller.pencil` (the
  matrix polynomial whose determinant is the characteristic polynomial) the sweep's
  kernel :meth:`~Controller.closed_loop_fast` is LAPACK-free and certified, with
  :meth:`~Controller.closed_loop_reference` (``eig``) as fallback;
- :meth:`~Controller.lapack_free`: which stages compile without LAPACK calls (the
  engine shards those over several host devices; tests check it against the HLO);
- :meth:`~Controller.gain_conditions`: analytic conditions of its own stored over
  configuration × gains (e.g. Prop. 5's exact condition for ``damping_velocity``);
- its sweep-file keys (:meth:`~Controller.from_table`) and an :meth:`~Controller.example`
  parameter set for the generic tests.

:mod:`kdm_sweep.controllers` maps the sweep file's ``controller.kind`` to the class.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from ..numerics import hurwitz
from ..physics import environment as env
from ..physics import exact_passivity as exact
from ..physics import passivity as pas

__all__ = ["Controller", "Point", "Condition", "STAGES"]

STAGES = ("passivity", "closed_loop")  # the stages whose kernels a controller supplies


class Point(NamedTuple):
    """One grid point: ``J`` (6 x n) at the expression point in the sweep's frame, the
    inertia ``M``, the gains ``Kp``, ``Ki``, ``B`` (n x n) and the selection ``S`` (6 x 6)."""

    J: jax.Array
    M: jax.Array
    Kp: jax.Array
    Ki: jax.Array
    B: jax.Array
    S: jax.Array


class Condition(NamedTuple):
    """A kind's own stored condition over configuration × gains: ``fn(M, g)`` with the
    inertia ``M`` and the gain point ``g = (kp, ki, b)`` (scalars), one value per point."""

    name: str
    dtype: str  # "i1" (a flag) or "f8"
    long_name: str
    fn: object


class Controller(abc.ABC):
    """Base class of the controller kinds (see the module docstring).

    Class attributes: ``name`` (``controller.kind``), ``equation`` (the paper's equation
    of its admittance), ``keys`` (its own ``[controller]`` keys), ``selects`` (False:
    the kind measures ``Jᵀ w_e`` and has only the identity selection).
    """

    name: ClassVar[str]
    equation: ClassVar[str] = ""
    keys: ClassVar[tuple[str, ...]] = ()
    selects: ClassVar[bool] = True
    tol: ClassVar[float] = pas.DEFAULT_TOL

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "__dataclass_fields__" not in cls.__dict__:
            dataclasses.dataclass(frozen=True)(cls)
        fields = dataclasses.fields(cls)
        data = [f.name for f in fields if not f.metadata.get("static", False)]
        meta = [f.name for f in fields if f.metadata.get("static", False)]

        # The class is part of the static data: two kinds with the same (e.g. no) fields must
        # not share a jit cache entry (jaxlib's treedefs of register_dataclass compare equal then).
        def flatten(obj):
            return [getattr(obj, n) for n in data], (type(obj), tuple(getattr(obj, n) for n in meta))

        def unflatten(aux, children):
            kind, values = aux
            obj = object.__new__(kind)
            for n, v in zip(data + meta, list(children) + list(values)):
                object.__setattr__(obj, n, v)
            return obj

        jax.tree_util.register_pytree_node(cls, flatten, unflatten)

    # ---- sweep files ------------------------------------------------------
    @classmethod
    def from_table(cls, table: dict, n: int) -> "Controller":
        """The controller from its ``[controller]`` table (``kind`` already checked; the
        keys are checked against ``keys``). ``ConfigError`` with the key path."""
        return cls()

    @classmethod
    def example(cls, n: int) -> "Controller":
        """A non-default parameter set, for the generic tests over the registry."""
        return cls()

    def describe(self) -> dict:
        """Parameters as root attributes of the result file (name -> str/float)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v if isinstance(v, (str, int, float)) else str(v)
        return out

    # ---- the admittance and Property 1 --------------------------------------
    @abc.abstractmethod
    def admittance(self, s, p: Point):
        """``Y(s)``: the output admittance the sweep tests, at complex ``s``."""

    @abc.abstractmethod
    def closed_forms(self, p: Point):
        """``(poles, K0, lim s Y)``: the finite poles other than ``s = 0``, the residue at
        the PI pole ``s = 0`` and the first Markov parameter (SPEC §4)."""

    def hermitian(self, w, p: Point):
        """``H(ω) = Y(jω) + Y(jω)ᴴ`` (SPEC §4) at one real ω. Default: from
        :meth:`admittance`. A kind whose ``H`` has a product form free of the cancellation
        of ``Y + Yᴴ`` (where ``|H| << |Y|``, e.g. ``O(ω)`` below the PI corner) gives it here."""
        return pas.hermitian_part(self.admittance(1j * w, p))

    def passivity_reference(self, p: Point, omega):
        """``(passivity_index, passivity_omega, passive)`` by ``eigvalsh`` of :meth:`hermitian`."""
        nu, _ = self._nu_reference(p)(omega)
        index, where = pas.grid_index(nu, omega)
        return index, where, pas.property1(*self.closed_forms(p), index, self.tol)

    def _nu_reference(self, p: Point):
        def nu(w):
            H = jax.vmap(lambda x: self.hermitian(x, p))(w)
            return pas.normalized_min_eig(H), jnp.ones(w.shape, bool)
        return nu

    def passivity(self, p: Point, omega):
        """``(passivity_index, passivity_omega, passive, verified)``: the sweep's kernel.
        Where ``verified`` is False the engine uses :meth:`passivity_reference`. Default:
        the reference itself, always verified."""
        return (*self.passivity_reference(p, omega), jnp.asarray(True))

    @abc.abstractmethod
    def realisation(self, p: Point):
        """``(A, Bm, C)``: ``Y(s) = C (sI - A)⁻¹ Bm`` (strictly proper; see
        :func:`kdm_sweep.physics.admittance.pi_realisation`)."""

    def nu_function(self, p: Point, fast: bool = True):
        """``ω (array) -> (ν(ω), verified)``. Default: ``eigvalsh`` (always verified); a
        kind with a certified fast path returns it for ``fast``."""
        return self._nu_reference(p)

    def passivity_refined(self, p: Point, omega, plan: exact.IndexPlan, fast: bool = True):
        """``(index_grid, ω_grid, passive_grid, index, ω at the index, verified)``: the grid
        verdict of :meth:`passivity` from ν on the grid points of ``plan`` and the global
        index over ``[ω_1, ω_W]`` refined from all its samples
        (:func:`~kdm_sweep.physics.exact_passivity.refined_index`)."""
        nu = self.nu_function(p, fast)
        v, ok = nu(jnp.asarray(plan.samples))
        g_index, g_omega = pas.grid_index(v[plan.grid], omega)
        passive = pas.property1(*self.closed_forms(p), g_index, self.tol)
        index, where, ok2 = exact.refined_index(nu, plan, v)
        return g_index, g_omega, passive, index, where, jnp.all(ok) & ok2

    def passivity_zeros(self, p: Point, omega):
        """``(A, Bm, C, ω_lo, ω_hi)``: what the host needs for the breakpoints of the exact
        test (:func:`~kdm_sweep.physics.exact_passivity.breakpoints_host`)."""
        return exact.zeros_inputs(self.realisation(p), self.closed_forms(p), omega)

    def passivity_exact(self, p: Point, omega, grid, zeros, fast: bool = True):
        """``(passivity_index, passivity_omega, passive, certified, verified)``: Property 1
        decided over the whole axis without a grid, at a point whose grid verdict is
        passive; ``grid``: this point's :meth:`passivity_refined` outputs but the flag;
        ``zeros``: its breakpoints ``(b, rcond)``. Where ``verified`` is False, recompute
        with ``fast=False``."""
        return exact.exact_verdict(self.nu_function(p, fast), self.realisation(p), omega, grid, zeros, self.tol)

    def gain_conditions(self) -> tuple[Condition, ...]:
        """The kind's own conditions stored over configuration × gains. Default: none."""
        return ()

    # ---- the closed loop with the environment (SPEC §5) ----------------------
    @abc.abstractmethod
    def state_matrix(self, p: Point, r, K_e, D_e):
        """The closed-loop state matrix with the spring/damper at ``r`` from the
        expression point (docs/derivations.md)."""

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        """``(C_0, …, C_d)``: the ascending n x n coefficients (nested lists of per-point
        scalars) of ``P(λ) = Σ_k C_k λ^k`` with ``det(λI - A) = det P(λ) / det C_d`` for
        :meth:`state_matrix` ``A`` (e.g. :func:`~kdm_sweep.physics.environment.pi_pencil_lists`);
        ``one``: see :func:`~kdm_sweep.numerics.hurwitz.materialise`. Default: None (no
        fast path; the closed loop is ``eig``)."""
        return None

    def has_pencil(self) -> bool:
        return type(self).pencil is not Controller.pencil

    def closed_loop_reference(self, p: Point, r, K_e, D_e):
        """``(spectral_abscissa, stability_class)`` by ``eig`` of :meth:`state_matrix`."""
        alpha, lam = env.spectral_abscissa(self.state_matrix(p, r, K_e, D_e))
        return alpha, env.stability_class(alpha, lam)

    def closed_loop_fast(self, p: Point, r, K_e, D_e):
        """``(spectral_abscissa, stability_class, verified)``: the sweep's kernel. With a
        :meth:`pencil`, Routh tests on its characteristic polynomial
        (:func:`~kdm_sweep.numerics.hurwitz.pencil_abscissa_class`, no LAPACK), verified
        where α holds to ``VERIFY_REL · max(1, max|λ|)`` under the coefficients' rounding
        (clusters of roots are not: the engine recomputes those with
        :meth:`closed_loop_reference`). Without one, the reference, verified."""
        one = hurwitz.opaque_one(p.J[0, 0])
        C = self.pencil(p, r, K_e, D_e, one)
        if C is None:
            return (*self.closed_loop_reference(p, r, K_e, D_e), jnp.asarray(True))
        alpha, _, cls, ok = hurwitz.pencil_abscissa_class(C, one=one, certify=True)
        return alpha, cls, ok

    def closed_loop(self, p: Point, r, K_e, D_e):
        """``(spectral_abscissa, stability_class)`` at one point: the fast path where it
        is verified, else ``eig`` (both are evaluated here; the sweep evaluates the
        reference only at the unverified points)."""
        if not self.has_pencil():
            return self.closed_loop_reference(p, r, K_e, D_e)
        *fast, ok = self.closed_loop_fast(p, r, K_e, D_e)
        ref = self.closed_loop_reference(p, r, K_e, D_e)
        return tuple(jnp.where(ok, f, x) for f, x in zip(fast, ref))

    def lapack_free(self, stage: str, n: int) -> bool:
        """Whether the compiled kernel of ``stage`` (``passivity``, ``closed_loop``) has
        no LAPACK call for ``n`` joints. Default: the closed loop if the kind has a
        :meth:`pencil`."""
        return stage == "closed_loop" and self.has_pencil()
