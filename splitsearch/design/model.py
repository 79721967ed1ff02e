"""The universal dynamic model of a power-split powertrain (thesis ch. 3, Eqs. 3.1-3.17; Eqs. 4.6-4.9).

The symbolic layer derives everything once per design from its kinematic matrix D (4 shafts:
engine, output, MG1, MG2; see :meth:`Design.D_kinematic`) and the diagonal inertia matrix J of
Eq. (3.17); it hands numeric code lambdified numpy functions. Node order everywhere:
``(engine, output, MG1, MG2)``; the output node is the shaft before the final drive, its inertia
is the vehicle's ``m R_tire² / K²`` (Eq. 3.17) and its torque includes the road load.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np
import sympy as sp

from splitsearch.design.codes import Design, gear_substitutions
from splitsearch.design.kinematics import has_exact_route, kinematic_D_exact
from splitsearch.errors import SingularDesignError

NODE_ORDER = ("engine", "output", "MG1", "MG2")

INERTIA_SYMBOLS = tuple(sp.Symbol(n, positive=True) for n in ("I_e", "J_out", "I_MG1", "I_MG2"))
TORQUE_SYMBOLS = tuple(sp.Symbol(n, real=True) for n in ("T_e", "T_out", "T_MG1", "T_MG2"))
SPEED_SYMBOLS = tuple(sp.Symbol(n, real=True) for n in ("w_e", "w_out", "w_MG1", "w_MG2"))


def split_D(D: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """Eq. (4.6): D_EV (engine and output rows) and D_MG (MG1 and MG2 rows)."""
    return D[0:2, :], D[2:4, :]


def mg_speed_matrix(D: sp.Matrix) -> sp.Matrix:
    """Eq. (4.8): the 2×2 matrix N with [ω_MG1, ω_MG2] = N [ω_e, ω_out], N = -D_MG^-T D_EVᵀ."""
    D_ev, D_mg = split_D(D)
    if sp.cancel(D_mg.det()) == 0:
        raise SingularDesignError("D_MG is singular: the MG speeds do not follow from ω_e and ω_out")
    return (-(D_mg.T).inv() * D_ev.T).applyfunc(sp.cancel)


def ev_speed_matrix(D: sp.Matrix) -> sp.Matrix:
    """Eq. (4.9): the 2×2 matrix with [ω_e, ω_out] = -D_EV^-T D_MGᵀ [ω_MG1, ω_MG2]."""
    D_ev, D_mg = split_D(D)
    if sp.cancel(D_ev.det()) == 0:
        raise SingularDesignError("D_EV is singular: ω_e and ω_out do not follow from the MG speeds")
    return (-(D_ev.T).inv() * D_mg.T).applyfunc(sp.cancel)


def mg_torque_matrix(D: sp.Matrix) -> sp.Matrix:
    """Quasi-static torque relation (Eq. 3.2 with Ω̇ = 0): T = D F, so [T_MG1, T_MG2] = D_MG D_EV^-1 [T_e, T_out].

    T_out is the torque the powertrain receives at the output node (minus the road load it
    drives); with zero inertias the node torques balance the internal forces exactly.
    """
    D_ev, D_mg = split_D(D)
    if sp.cancel(D_ev.det()) == 0:
        raise SingularDesignError("D_EV is singular: no torque relation from engine and output")
    return (D_mg * D_ev.inv()).applyfunc(sp.cancel)


@dataclass(frozen=True)
class MechanicalPoints:
    """ω_e/ω_out with MG1 (``mg1``) or MG2 (``mg2``) at standstill, exact; None where none exists."""

    mg1: sp.Rational | None
    mg2: sp.Rational | None

    def as_floats(self) -> tuple[float | None, float | None]:
        return tuple(None if v is None else float(v) for v in (self.mg1, self.mg2))  # type: ignore[return-value]


def mechanical_points(design: Design, ratios) -> MechanicalPoints:
    """Mechanical points of a design at gear ratios K = R/S (section 4.3, from Eq. 4.8).

    Setting ω_MGi = 0 in Eq. (4.8): N[i,0] ω_e + N[i,1] ω_out = 0, so the MP is -N[i,1]/N[i,0].
    When N[i,0] = 0 the MG's speed does not depend on the engine and it stands still only with the
    output: there is no mechanical point for that MG (None). Computed in exact rationals.
    """
    analysis = analyze_mode(design, ratios)
    return MechanicalPoints(analysis.mp_mg1, analysis.mp_mg2)


class UniversalModel:
    """Eq. (3.4) for one design: Ω̇ = J^-1/2 (I - E(EᵀE)^-1 Eᵀ) J^-1/2 T with E = J^-1/2 D (Eq. 3.3).

    Derived symbolically once (gear radii and inertias as symbols), then lambdified. Numeric
    methods take gear ratios K per PG (see :func:`gear_substitutions`) and inertias in kg·m²
    ``(I_e, J_out, I_MG1, I_MG2)``, and broadcast over leading array dimensions of the torques.
    """

    def __init__(self, design: Design):
        self.design = design
        self.D = design.D_kinematic()
        self.gear_symbols = sorted(
            {s for pair in design.gear_symbols() for s in pair}, key=lambda s: s.name
        )
        J = sp.diag(*INERTIA_SYMBOLS)
        J_inv_sqrt = sp.diag(*[1 / sp.sqrt(s) for s in INERTIA_SYMBOLS])
        E = J_inv_sqrt * self.D  # Eq. (3.3)
        EtE = (E.T * E).applyfunc(sp.cancel)
        if sp.cancel(EtE.det()) == 0:
            raise SingularDesignError(f"{design.code}: EᵀE is singular; the design is not two-DOF")
        EtE_inv = EtE.adjugate() / sp.cancel(EtE.det())
        A = sp.eye(4) - E * EtE_inv * E.T  # Eq. (3.15)
        self.M = J_inv_sqrt * A * J_inv_sqrt  # Eq. (3.4): Ω̇ = M T (left unsimplified; lambdify uses CSE)
        # Internal forces F = (EᵀE)^-1 Eᵀ J^-1/2 T (from Eqs. 3.12-3.14).
        self.F = EtE_inv * E.T * J_inv_sqrt
        self.J = J
        args = (*INERTIA_SYMBOLS, *self.gear_symbols)
        self._M = _lambdify_matrix(args, self.M)
        self._F = _lambdify_matrix(args, self.F)
        self._N = _lambdify_matrix(tuple(self.gear_symbols), _try(mg_speed_matrix, self.D))
        self._Nev = _lambdify_matrix(tuple(self.gear_symbols), _try(ev_speed_matrix, self.D))
        self._Tmg = _lambdify_matrix(tuple(self.gear_symbols), _try(mg_torque_matrix, self.D))
        self._Dnum = _lambdify_matrix(tuple(self.gear_symbols), self.D)

    # -- numeric helpers
    def _gear_values(self, ratios) -> list[float]:
        """Float values of ``self.gear_symbols`` (same convention as :func:`gear_substitutions`)."""
        key = tuple(float(k) for k in ratios[: self.design.n_pgs])
        if len(key) < self.design.n_pgs or min(key) <= 0:
            gear_substitutions(self.design, ratios)  # raises the descriptive error
        values = {}
        for (ring, sun), kind, k in zip(self.design.gear_symbols(), self.design.pg_kinds, key):
            if kind == "p":
                values[ring], values[sun] = k, 1.0
            else:
                values[ring], values[sun] = 1.0, 1.0 / k
        return [values[s] for s in self.gear_symbols]

    def D_numeric(self, ratios) -> np.ndarray:
        """D (4×2) at gear ratios K."""
        return self._Dnum(*self._gear_values(ratios))

    def dynamics_matrix(self, inertias_kgm2, ratios) -> np.ndarray:
        """The 4×4 matrix M of Eq. (3.4) at the given inertias and gear ratios."""
        return self._M(*inertias_kgm2, *self._gear_values(ratios))

    def acceleration(self, torques_nm, inertias_kgm2, ratios) -> np.ndarray:
        """Ω̇ in rad/s² for node torques T (..., 4) in N·m, Eq. (3.4)."""
        M = self.dynamics_matrix(inertias_kgm2, ratios)
        return np.asarray(torques_nm, dtype=float) @ M.T

    def internal_forces(self, torques_nm, inertias_kgm2, ratios) -> np.ndarray:
        """Internal gear forces F (..., n_columns) that make J Ω̇ + D F = T (Eq. 3.2)."""
        F = self._F(*inertias_kgm2, *self._gear_values(ratios))
        return np.asarray(torques_nm, dtype=float) @ F.T

    def mg_speeds(self, engine_speed_radps, output_speed_radps, ratios) -> np.ndarray:
        """[ω_MG1, ω_MG2] (..., 2) from ω_e and ω_out by Eq. (4.8)."""
        N = self._require(self._N, "D_MG")(*self._gear_values(ratios))
        ev = np.stack(np.broadcast_arrays(engine_speed_radps, output_speed_radps), axis=-1)
        return ev @ N.T

    def ev_speeds(self, mg1_speed_radps, mg2_speed_radps, ratios) -> np.ndarray:
        """[ω_e, ω_out] (..., 2) from the MG speeds by Eq. (4.9)."""
        N = self._require(self._Nev, "D_EV")(*self._gear_values(ratios))
        mg = np.stack(np.broadcast_arrays(mg1_speed_radps, mg2_speed_radps), axis=-1)
        return mg @ N.T

    def node_speeds(self, engine_speed_radps, output_speed_radps, ratios) -> np.ndarray:
        """Ω = (ω_e, ω_out, ω_MG1, ω_MG2) (..., 4) satisfying DᵀΩ = 0."""
        mg = self.mg_speeds(engine_speed_radps, output_speed_radps, ratios)
        ev = np.stack(np.broadcast_arrays(engine_speed_radps, output_speed_radps), axis=-1)
        return np.concatenate([ev, mg], axis=-1)

    def static_mg_torques(self, engine_torque_nm, output_torque_nm, ratios) -> np.ndarray:
        """[T_MG1, T_MG2] (..., 2) balancing T_e and T_out with no inertia (see :func:`mg_torque_matrix`)."""
        T = self._require(self._Tmg, "D_EV")(*self._gear_values(ratios))
        ev = np.stack(np.broadcast_arrays(engine_torque_nm, output_torque_nm), axis=-1)
        return ev @ T.T

    @staticmethod
    def _require(fn, what):
        if fn is None:
            raise SingularDesignError(f"{what} is singular for this design")
        return fn


def _try(fn: Callable, D: sp.Matrix):
    try:
        return fn(D)
    except SingularDesignError:
        return None


def _lambdify_matrix(args, matrix: sp.Matrix | None):
    """Lambdify a matrix to a function returning a float ndarray of its shape (scalar args)."""
    if matrix is None:
        return None
    f = sp.lambdify(args, matrix, modules="numpy", cse=True)
    shape = matrix.shape

    def call(*values):
        return np.asarray(f(*values), dtype=float).reshape(shape)

    return call


@functools.lru_cache(maxsize=256)
def model_for(code: str) -> UniversalModel:
    """A cached :class:`UniversalModel` for a design code."""
    return UniversalModel(Design.parse(code))


@dataclass(frozen=True)
class ModeAnalysis:
    """Mechanical points, lever lengths and split type of one mode at given gear ratios (exact)."""

    mp_mg1: sp.Rational | None
    mp_mg2: sp.Rational | None
    alpha: sp.Rational | None  # MG1 lever length (Appendix B); None = infinite (MG speed ∝ ω_e − ω_out)
    beta: sp.Rational | None
    split_type: str  # input-split, compound-split, output-split, series

    @property
    def mechanical_points(self) -> list[sp.Rational]:
        return [v for v in (self.mp_mg1, self.mp_mg2) if v is not None]


def _exact(value) -> sp.Expr:
    """An entry of an exact matrix as a rational (already one: as is; nsimplify costs milliseconds)."""
    return value if isinstance(value, sp.Rational) else sp.nsimplify(value)


def lever_lengths(N: sp.Matrix) -> list[sp.Rational | None]:
    """Appendix B, Eqs. (B.2)-(B.3): ω_MGi = (α/R_ia) ω_i + (1 − α) R_oa ω_o. With unit input and
    output gains, N[i] = (α K, (1 − α) K), so α = N[i,0] / (N[i,0] + N[i,1]); None when the sum is 0."""
    out = []
    for i in range(2):
        a, b = _exact(N[i, 0]), _exact(N[i, 1])
        out.append(None if a + b == 0 else sp.Rational(a / (a + b)))
    return out


def classify_split(alpha, beta) -> str:
    """Appendix B: input-split when a lever length is 0 (an MG on the output path), output-split
    when one is 1 (an MG on the input path), compound-split when neither; both 0/1: series."""
    ends = [v for v in (alpha, beta) if v is not None and v in (0, 1)]
    if len(ends) == 2:
        return "series"
    if any(v == 0 for v in ends):
        return "input-split"
    if any(v == 1 for v in ends):
        return "output-split"
    return "compound-split"


def analyze_mode(design: Design, ratios) -> ModeAnalysis:
    """MPs (section 4.3, Eq. 4.8), lever lengths and split type (Appendix B) of a design's mode.

    Exact throughout; a three-PG design's D at K comes from :func:`kinematic_D_exact` (no symbolic reduction)."""
    D = _D_at_exact(design, ratios)
    N = mg_speed_matrix(D)
    mps = []
    for i in range(2):
        a, b = _exact(N[i, 0]), _exact(N[i, 1])
        mps.append(None if a == 0 else sp.Rational(-b / a))
    alpha, beta = lever_lengths(N)
    return ModeAnalysis(mps[0], mps[1], alpha, beta, classify_split(alpha, beta))


def _D_at_exact(design: Design, ratios) -> sp.Matrix:
    """The 4-shaft kinematic D at gear ratios K, exact (sympy rationals)."""
    if has_exact_route(design):
        return sp.Matrix([[sp.Rational(v.numerator, v.denominator) for v in row] for row in kinematic_D_exact(design, ratios)])
    return design.D_kinematic().subs(gear_substitutions(design, ratios))


def D_at(design: Design, ratios) -> np.ndarray:
    """The 4-shaft kinematic D at gear ratios K, as floats."""
    if has_exact_route(design):
        return np.array([[float(v) for v in row] for row in kinematic_D_exact(design, ratios)], dtype=float)
    return np.array(design.D_kinematic().subs(gear_substitutions(design, ratios)).evalf(), dtype=float)


def dynamics_matrix_numeric(D: np.ndarray, inertias) -> np.ndarray:
    """Eq. (3.4) evaluated in numbers: M = J^-1/2 (I − E(EᵀE)^-1 Eᵀ) J^-1/2 with E = J^-1/2 D.

    For stages that need only one gear-ratio point (screening): it skips the symbolic derivation
    and equals :meth:`UniversalModel.dynamics_matrix` (tests/unit/test_model_properties.py).
    """
    j_inv_sqrt = 1.0 / np.sqrt(np.asarray(inertias, dtype=float))
    E = j_inv_sqrt[:, None] * D
    A = np.eye(len(j_inv_sqrt)) - E @ np.linalg.solve(E.T @ E, E.T)
    return j_inv_sqrt[:, None] * A * j_inv_sqrt[None, :]


def mg_speed_matrix_numeric(D: np.ndarray) -> np.ndarray:
    """Eq. (4.8) in numbers: N = −D_MG^-T D_EVᵀ."""
    return -np.linalg.solve(D[2:4].T, D[0:2].T)


@dataclass(frozen=True)
class ModeMatrices:
    """One mode's numbers at a vehicle's inertias and gear ratios: everything the numeric layer needs.

    ``M`` is Eq. (3.4) (Ω̇ = M T), ``M_locked`` the same with the engine shaft held at rest (one
    DOF left), ``N`` Eq. (4.8) ([ω_MG1, ω_MG2] = N [ω_e, ω_out]), ``F`` the internal forces
    (F = F T), ``drive`` the torque delivered to the vehicle node, −(D F)_out, as a row on T, and
    ``static`` the quasi-static split [T_MG1, T_MG2] = static [T_e, T_out] (Ω̇ = 0).

    Two routes give the same matrices to rounding: :meth:`build` evaluates Eq. (3.4) in numbers
    (the DP and the screening stages), :meth:`from_model` evaluates the symbolic derivation of
    :class:`UniversalModel` (the simulation). They differ in the last bits, and the forward
    simulation's discrete decisions amplify that (≈ 4e-4 of FTP75 fuel), so each consumer keeps
    its route and its pinned figures.
    """

    design: Design
    D: np.ndarray
    M: np.ndarray
    M_locked: np.ndarray
    N: np.ndarray
    F: np.ndarray
    drive: np.ndarray
    static: np.ndarray

    @classmethod
    def build(cls, design: Design, inertias, ratios, D: np.ndarray | None = None) -> "ModeMatrices":
        """Numeric route: D at K (or the given ``D``, already :func:`D_at`), then Eq. (3.4) and Eq. (4.8) in numbers."""
        D = D_at(design, ratios) if D is None else D
        return cls._assemble(design, D, dynamics_matrix_numeric(D, inertias), mg_speed_matrix_numeric(D), inertias)

    @classmethod
    def from_model(cls, model: UniversalModel, inertias, ratios) -> "ModeMatrices":
        """Symbolic route: the lambdified :class:`UniversalModel` at K and J."""
        ratios = list(ratios)
        D = model.D_numeric(ratios)
        N = np.column_stack([model.mg_speeds(1.0, 0.0, ratios), model.mg_speeds(0.0, 1.0, ratios)])
        out = cls._assemble(model.design, D, model.dynamics_matrix(inertias, ratios), N, inertias)
        static = np.column_stack([model.static_mg_torques(1.0, 0.0, ratios), model.static_mg_torques(0.0, 1.0, ratios)])
        return cls(out.design, out.D, out.M, out.M_locked, out.N, out.F, out.drive, static)

    @classmethod
    def _assemble(cls, design, D, M, N, inertias) -> "ModeMatrices":
        J_inv = np.diag(1.0 / np.asarray(inertias, dtype=float))
        F = np.linalg.solve(D.T @ J_inv @ D, D.T @ J_inv)
        D_locked = np.column_stack([D, np.array([1.0, 0.0, 0.0, 0.0])])
        try:
            static = D[2:4] @ np.linalg.inv(D[0:2])
        except np.linalg.LinAlgError:
            static = np.full((2, 2), np.nan)
        return cls(design, D, M, dynamics_matrix_numeric(D_locked, inertias), N, F, -(D[1, :] @ F), static)

    def joined_mg_speed(self, join_mg: int, engine_speed_radps, output_speed_radps):
        """Speed of MG ``join_mg`` (0: MG1, 1: MG2) by Eq. (4.8): zero at a synchronous shift point."""
        return self.N[join_mg, 0] * engine_speed_radps + self.N[join_mg, 1] * output_speed_radps
