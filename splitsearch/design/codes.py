"""Design codes and the kinematic matrix D (thesis ch. 3, Rules 1-5; section 4.1).

A *design* is a set of gear connections: which gear node (carrier, ring, sun) of which planetary
gear (PG) sits on which shaft. Its canonical **design code** lists one group per shaft, in the
thesis's row order, and one character per PG inside each group (PG1 first):

======  =====================================================================================
group   shaft
======  =====================================================================================
1       engine
2       output (to the final drive)
3       MG1
4       MG2 -- or the word ``out`` when MG2 sits on the output shaft (Toyota THS, Table 3.1)
5...    free-rolling nodes (designs with three or more PGs, Rule 5), one group each
======  =====================================================================================

Characters: ``C`` carrier (node coefficient R+S), ``R`` ring (-R), ``S`` sun (-S), ``0`` not on
that shaft (Rule 3 and Rule 4). A gear node that appears on no shaft is grounded, so a
power-ratio PG has exactly one node absent. Rule 2 fixes the number of shafts: a design with
``n`` PGs has ``n + 2`` of them (MG2 written as ``out`` shares the output shaft and adds none).

A compound (Ravigneaux) PG is described, as in section 3.3.3, as two PG columns that share one
ring and one carrier: a *front* set with node coefficients carrier R-S_f, ring -R, sun +S_f
(Eq. 3.29) and a *rear* set with carrier R+S_r, ring -R, sun -S_r (Eq. 3.28). Such a code ends
in a kinds token ``/`` + one letter per PG: ``p`` plain PG, ``f`` front set, ``r`` rear set (an
``f`` is always followed by its ``r``). Example, the Lexus GS450 of Eq. (3.30):
``C00 RCC S00 00S 0S0 /pfr``. Codes of plain-PG designs carry no kinds token.

Examples (Table 3.1):

* Toyota Prius THS: ``C R S out``
* GM two-mode (Holmes et al. 2003): ``C0 0C S0 RS`` (input split), ``C0 0C SR RS`` (compound)
* GM three-PG (Schmidt 1999), mode 1 of Eq. (3.21): ``R00 00C SR0 0SS CC0``

Everything here is symbolic (sympy); numeric code receives lambdified functions from
``splitsearch.design.model``.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass

import sympy as sp

from splitsearch.errors import DesignCodeError

NODES = "CRS"
NODE_NAMES = {"C": "carrier", "R": "ring", "S": "sun"}
KINDS = "pfr"
MG2_ON_OUTPUT = "out"


def code_id(code: str) -> str:
    """A design's stable identifier from its canonical code: ``d`` and the first 10 hex digits of
    the code's SHA-1 (the ``design_id`` of every stage table)."""
    return "d" + hashlib.sha1(code.encode()).hexdigest()[:10]


@dataclass(frozen=True)
class Design:
    """One set of gear connections. Build it with :meth:`Design.parse`; print it with ``.code``.

    ``rows`` holds one string per shaft (engine, output, MG1, [MG2], free...), one character per
    PG; ``mg2_on_output`` says MG2 shares the output shaft; ``kinds`` is one of ``p``/``f``/``r``
    per PG.
    """

    rows: tuple[str, ...]
    mg2_on_output: bool = False
    kinds: tuple[str, ...] = ()

    # ------------------------------------------------------------------ parsing / printing
    @classmethod
    def parse(cls, code: str) -> "Design":
        """Parse a design code (see the module docstring); raise :class:`DesignCodeError`."""
        if not isinstance(code, str) or not code.strip():
            raise DesignCodeError("design code is empty; expected groups like 'C0 0C S0 RS'")
        tokens = code.split()
        kinds: tuple[str, ...] = ()
        if tokens[-1].startswith("/"):
            kinds = tuple(tokens[-1][1:])
            tokens = tokens[:-1]
            if not kinds:
                raise DesignCodeError(f"design code {code!r}: kinds token '/' names no PG kinds")
        if len(tokens) < 4:
            raise DesignCodeError(
                f"design code {code!r} has {len(tokens)} group(s); expected at least 4 "
                "(engine, output, MG1, MG2), e.g. 'C0 0C S0 RS'"
            )
        mg2_on_output = tokens[3].lower() == MG2_ON_OUTPUT
        rows = []
        for position, token in enumerate(tokens):
            if position == 3 and mg2_on_output:
                continue
            if position != 3 and token.lower() == MG2_ON_OUTPUT:
                raise DesignCodeError(
                    f"design code {code!r}: 'out' is allowed only as the 4th (MG2) group"
                )
            rows.append(token.upper())
        design = cls(tuple(rows), mg2_on_output, kinds)
        design.validate(code)
        return design

    def validate(self, code: str | None = None) -> None:
        """Check the connections obey Rules 1-4; raise :class:`DesignCodeError` naming the fault."""
        where = f"design code {code or self.code!r}"
        widths = {len(r) for r in self.rows}
        if len(widths) != 1:
            raise DesignCodeError(
                f"{where}: groups have different lengths {sorted(widths)}; every group needs one "
                "character per PG"
            )
        n_pgs = widths.pop()
        for label, row in zip(self.row_labels_for(n_pgs, len(self.rows)), self.rows):
            bad = sorted(set(row) - set("CRS0"))
            if bad:
                hint = " (use the digit 0, not the letter O)" if "O" in bad else ""
                raise DesignCodeError(
                    f"{where}: group {label} has {''.join(bad)!r}; allowed characters are C, R, S, 0{hint}"
                )
        expected_rows = n_pgs + 2
        if len(self.rows) != expected_rows:
            mg2 = " (MG2 'out' shares the output shaft)" if self.mg2_on_output else ""
            raise DesignCodeError(
                f"{where}: {n_pgs} PG(s) need {expected_rows} shafts by Rule 2, the code gives "
                f"{len(self.rows)}{mg2}"
            )
        kinds = self.kinds or ("p",) * n_pgs
        if len(kinds) != n_pgs or set(kinds) - set(KINDS):
            raise DesignCodeError(
                f"{where}: kinds token must give one of p, f, r for each of the {n_pgs} PG(s)"
            )
        labels = self.row_labels
        for j in range(n_pgs):
            column = [row[j] for row in self.rows]
            for node in NODES:
                on = [labels[i] for i, c in enumerate(column) if c == node]
                if len(on) > 1:
                    raise DesignCodeError(
                        f"{where}: the {NODE_NAMES[node]} of PG{j + 1} is on {len(on)} shafts "
                        f"({', '.join(on)}); a gear node can sit on one shaft only"
                    )
            connected = sum(c != "0" for c in column)
            if connected < 2:
                raise DesignCodeError(
                    f"{where}: PG{j + 1} has {connected} connected node(s); a power-split PG has 3, "
                    "a power-ratio PG 2 (one grounded)"
                )
        for j, kind in enumerate(kinds):
            if kind == "f" and (j + 1 >= n_pgs or kinds[j + 1] != "r"):
                raise DesignCodeError(f"{where}: Ravigneaux front set PG{j + 1} must be followed by its rear set 'r'")
            if kind == "r" and (j == 0 or kinds[j - 1] != "f"):
                raise DesignCodeError(f"{where}: Ravigneaux rear set PG{j + 1} must follow its front set 'f'")
            if kind == "f":
                for node in "CR":
                    a = [i for i, row in enumerate(self.rows) if row[j] == node]
                    b = [i for i, row in enumerate(self.rows) if row[j + 1] == node]
                    if a != b:
                        raise DesignCodeError(
                            f"{where}: the Ravigneaux sets PG{j + 1}/PG{j + 2} share one "
                            f"{NODE_NAMES[node]}; put it on the same shaft in both columns"
                        )

    @property
    def code(self) -> str:
        """The canonical code: single spaces, upper-case nodes, kinds token only when needed."""
        groups = list(self.rows[:3])
        groups.append(MG2_ON_OUTPUT if self.mg2_on_output else self.rows[3])
        groups.extend(self.rows[3 if self.mg2_on_output else 4 :])
        if self.kinds and set(self.kinds) != {"p"}:
            groups.append("/" + "".join(self.kinds))
        return " ".join(groups)

    def __str__(self) -> str:
        return self.code

    # ------------------------------------------------------------------ structure
    @property
    def n_pgs(self) -> int:
        return len(self.rows[0])

    @property
    def pg_kinds(self) -> tuple[str, ...]:
        return self.kinds or ("p",) * self.n_pgs

    @staticmethod
    def row_labels_for(n_pgs: int, n_rows: int, mg2_on_output: bool = False) -> list[str]:
        main = ["engine", "output", "MG1"] + ([] if mg2_on_output else ["MG2"])
        free = [f"free{i + 1}" for i in range(max(0, n_rows - len(main)))]
        return (main + free)[:n_rows]

    @property
    def row_labels(self) -> list[str]:
        return self.row_labels_for(self.n_pgs, len(self.rows), self.mg2_on_output)

    @property
    def n_main_rows(self) -> int:
        """Shafts with a power source or the vehicle: 4, or 3 when MG2 is on the output shaft."""
        return 3 if self.mg2_on_output else 4

    @property
    def n_free_rows(self) -> int:
        return len(self.rows) - self.n_main_rows

    def pg_class(self, j: int) -> str:
        """``split`` (three nodes connected) or ``ratio`` (one node grounded) for PG j (0-based)."""
        return "split" if all(any(row[j] == n for row in self.rows) for n in NODES) else "ratio"

    @property
    def kind(self) -> str:
        """Design class as used by the enumerator: e.g. ``split+ratio`` or ``split+split``."""
        return "+".join(self.pg_class(j) for j in range(self.n_pgs))

    @property
    def design_id(self) -> str:
        """A stable identifier: a hash of the canonical code (does not depend on enumeration order)."""
        return code_id(self.code)

    def swapped(self) -> "Design":
        """The same two-PG design with PG1 and PG2 relabelled (columns swapped)."""
        if self.n_pgs != 2 or set(self.pg_kinds) != {"p"}:
            raise DesignCodeError("swapped() applies to two plain PGs only")
        return Design(tuple(row[::-1] for row in self.rows), self.mg2_on_output, self.kinds)

    # ------------------------------------------------------------------ symbols and D
    def gear_symbols(self) -> list[tuple[sp.Symbol, sp.Symbol]]:
        """(ring radius, sun radius) symbols per PG column, positive (Rule 3).

        Plain PG j: ``R{j}``, ``S{j}``. A Ravigneaux pair at columns j, j+1 shares ``R{j}``; its suns
        are ``Sf`` and ``Sr`` (Eqs. 3.28-3.29), numbered ``Sf{j}``/``Sr{j}`` if a design has more pairs.
        """
        return _gear_symbols(self.pg_kinds)

    def node_coefficient(self, node: str, j: int) -> sp.Expr:
        """Rule 3: R+S for a carrier, -R for a ring, -S for a sun; a front set's sun is +S_f (Eq. 3.29)."""
        ring, sun = self.gear_symbols()[j]
        if node == "0":
            return sp.Integer(0)
        if self.pg_kinds[j] == "f":
            return {"C": ring - sun, "R": -ring, "S": sun}[node]
        return {"C": ring + sun, "R": -ring, "S": -sun}[node]

    def D_full(self) -> sp.Matrix:
        """The kinematic matrix D by Rules 1-4: one row per shaft (free-rolling rows last), one column per PG."""
        return sp.Matrix(
            [[self.node_coefficient(c, j) for j, c in enumerate(row)] for row in self.rows]
        )

    def D(self, eliminate: tuple[int, ...] | None = None) -> sp.Matrix:
        """D reduced by Rule 5: the free-rolling rows eliminated, leaving one row per main shaft.

        Each free-rolling row d gives dᵀF = 0 (its node carries no inertia, Eqs. 3.22, 3.26, 3.31,
        3.34); one internal force is solved from it and substituted into the other columns.
        ``eliminate`` names (0-based) the PG column whose force is solved from each free row, in
        order; by default the last column the row touches. Any choice gives the same column space,
        hence the same kinematics and dynamics; the printed matrices of the thesis correspond to
        particular choices.
        """
        full = self.D_full()
        if self.n_free_rows == 0:
            return full
        try:
            return _reduce(full, self.n_main_rows, eliminate)
        except DesignCodeError as exc:  # name the design (the row numbers are its free-rolling rows)
            raise DesignCodeError(f"design code {self.code!r}: {exc}") from None

    def D_kinematic(self) -> sp.Matrix:
        """The 4-shaft matrix (engine, output, MG1, MG2) used by the model and the screening stages.

        For a design with MG2 on the output shaft (THS), MG2 gets its own row and a rigid-coupling
        column ``[0, 1, 0, -1]`` (ω_out - ω_MG2 = 0) is appended; the dynamics of Eq. (3.4) are then the
        same as with the 3×1 D and the MG2 inertia lumped on the output node.
        """
        return _kinematic(self.D(), self.mg2_on_output)


@functools.lru_cache(maxsize=64)
def _gear_symbols(kinds: tuple[str, ...]) -> list[tuple[sp.Symbol, sp.Symbol]]:
    n_pairs = sum(k == "f" for k in kinds)
    out: list[tuple[sp.Symbol, sp.Symbol]] = []
    for j, kind in enumerate(kinds):
        i = j + 1
        if kind == "p":
            out.append((sp.Symbol(f"R{i}", positive=True), sp.Symbol(f"S{i}", positive=True)))
        elif kind == "f":
            suffix = "" if n_pairs == 1 else str(i)
            out.append((sp.Symbol(f"R{i}", positive=True), sp.Symbol(f"Sf{suffix}", positive=True)))
        else:  # rear set: shares the ring of the front set before it
            suffix = "" if n_pairs == 1 else str(i - 1)
            out.append((out[j - 1][0], sp.Symbol(f"Sr{suffix}", positive=True)))
    return out


def _reduce(full: sp.Matrix, n_main: int, eliminate: tuple[int, ...] | None) -> sp.Matrix:
    main = full[:n_main, :]
    free = full[n_main:, :]
    n_cols = full.shape[1]
    # F = N F_kept; start with N = I and eliminate one force per free row (Rule 5).
    N = sp.eye(n_cols)
    kept = list(range(n_cols))
    for k in range(free.shape[0]):
        row = (free[k, :] * N).applyfunc(sp.cancel)
        touched = [c for c in range(N.shape[1]) if row[c] != 0]
        if not touched:
            raise DesignCodeError(
                f"free-rolling row {k + 1} constrains nothing after reduction (it is not a gear node)"
            )
        if eliminate is not None:
            if k >= len(eliminate) or eliminate[k] not in [kept[c] for c in touched]:
                raise DesignCodeError(
                    f"eliminate[{k}] must name a PG column touched by free row {k + 1}: "
                    f"{[kept[c] for c in touched]}"
                )
            pivot = kept.index(eliminate[k])
        else:
            pivot = touched[-1]
        # F_pivot = -sum_{c != pivot} row[c] / row[pivot] * F_c
        sub = sp.zeros(N.shape[1], N.shape[1] - 1)
        col = 0
        for c in range(N.shape[1]):
            if c == pivot:
                continue
            sub[c, col] = 1
            sub[pivot, col] = -row[c] / row[pivot]
            col += 1
        N = N * sub
        kept.pop(pivot)
    return (main * N).applyfunc(lambda e: sp.factor(sp.cancel(e)) if e.free_symbols else e)


def _kinematic(D: sp.Matrix, mg2_on_output: bool) -> sp.Matrix:
    if not mg2_on_output:
        return D
    rows = [list(D.row(0)) + [0], list(D.row(1)) + [1], list(D.row(2)) + [0], [0] * D.shape[1] + [-1]]
    return sp.Matrix(rows)


def D_to_text(D: sp.Matrix) -> str:
    """D as one line of text, rows in brackets: ``[[R1 + S1, 0], [0, R2 + S2], ...]``."""
    return "[" + ", ".join("[" + ", ".join(str(e) for e in D.row(i)) + "]" for i in range(D.rows)) + "]"


def gear_substitutions(design: Design, ratios: list | tuple) -> dict:
    """Exact numeric values of the gear symbols for gear ratios K = R/S, one per PG column.

    Plain PG j: R_j = K_j, S_j = 1 (a column may be scaled freely: the column space, hence the
    model, is unchanged). A Ravigneaux pair shares its ring: R = 1, S_f = 1/K_f, S_r = 1/K_r.
    Ratios are turned into exact rationals so range checks do not depend on rounding.
    """
    if len(ratios) < design.n_pgs:
        raise DesignCodeError(f"{design.code!r} needs {design.n_pgs} gear ratios, got {len(ratios)}")
    subs: dict = {}
    for j, ((ring, sun), kind) in enumerate(zip(design.gear_symbols(), design.pg_kinds)):
        if not math.isfinite(float(ratios[j])):
            raise DesignCodeError(f"gear ratio K{j + 1} = {ratios[j]}: must be a finite number > 0")
        k = exact_rational(ratios[j])
        if not k.is_positive:
            raise DesignCodeError(f"gear ratio K{j + 1} = {ratios[j]} must be > 0")
        if kind == "p":
            subs[ring], subs[sun] = k, sp.Integer(1)
        else:
            subs[ring] = sp.Integer(1)
            subs[sun] = 1 / k
    return subs


@functools.lru_cache(maxsize=4096)
def exact_rational(value) -> sp.Rational:
    """``sp.nsimplify(value, rational=True)`` (0.1 stays 1/10), cached: screening calls it per design
    with the same few ratios and bounds, and nsimplify parses text (milliseconds a call)."""
    if isinstance(value, sp.Rational):
        return value
    return sp.nsimplify(value, rational=True)
