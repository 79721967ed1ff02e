"""Clutched topologies and their modes (beyond the thesis: ch. 7's "clutches and more modes").

A **topology** is a design code's permanent connections plus clutches. Its *members* are the PG
nodes (``S1 C1 R1 S2 C2 R2 ...``, plain PGs), the four power shafts (``engine``, ``output``,
``MG1``, ``MG2``) and ground ``G``. A clutch joins two members: a node to ``G`` is a brake, a node
to a shaft or to another node, or a shaft to a shaft (the Volt's engine-to-MG1 clutch). In the
code, a node on no shaft is grounded as today -- unless it carries a clutch: then it floats when
its clutches are open. Examples (command line: code plus repeatable ``--clutch A-B``)::

    GM two-mode   "C0 0C S0 RS" --clutch R2-G --clutch R2-MG1
    Volt gen 1    "0 C 0 S"     --clutch R1-G --clutch R1-MG1 --clutch engine-MG1

A topology's rows need not obey Rule 2 (the Volt's engine and MG1 touch no gear): Rules 1-5
apply to each **mode**, i.e. each clutch state (2^k of them). In a mode, members joined by
permanent connections or engaged clutches turn as one shaft (union-find); a shaft that carries
no power source, the vehicle or ground is free-rolling, and Rule 5 eliminates it: a free shaft
on one PG only forces that PG's internal force to zero (the PG transmits nothing), one on two
PGs relates their forces. The mode's speeds are the solutions of the Willis equations Dᵀ Ω = 0
(Rule 3 coefficients, Eq. 3.4's constraint) with joined members equal and ground at rest,
solved exactly in rationals at given gear ratios K = R/S (R = K, S = 1 as
:func:`splitsearch.design.codes.gear_substitutions`).

Classes (:func:`classify`): ``locked`` (the output cannot turn), ``neutral`` (the output is not
determined by the shafts a controller drives -- engine, MG1, MG2 -- or its linkage has more
than two DOF), ``ev`` (the engine stands still or has no link to the output; ``mgs`` = MGs
coupled to the output), ``series`` (engine coupled to an MG, not to the output),
``fixed_gear`` (engine speed proportional to output speed, ``ratio`` = ω_e/ω_out) and, for
two-DOF modes with engine and output independent, the split type of Appendix B
(``input_split``, ``compound_split``, ``output_split``) from the lever lengths, with exact
mechanical points (Eq. 4.8 with ω_MG = 0). A two-DOF mode with engine and output independent
but only one MG coupled (the other decoupled or held) is ``one_mg_split``: Appendix B's types
need both levers, and that MG's power has no electrical partner (not an ECVT mode).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from fractions import Fraction

from splitsearch.design.codes import MG2_ON_OUTPUT, NODES, Design
from splitsearch.design.model import classify_split
from splitsearch.design.exact import nullspace, rank, solve_combination
from splitsearch.errors import DesignCodeError

SHAFTS = ("engine", "output", "MG1", "MG2")
GROUND = "G"
MAX_CLUTCHES = 6
CLASSES = ("locked", "neutral", "ev", "series", "fixed_gear", "input_split", "compound_split", "output_split", "one_mg_split")
PG_NODE_ORDER = "SCR"  # member order inside a PG, as the issue lists them (S1 C1 R1)


# ---------------------------------------------------------------------------- topology
@dataclass(frozen=True)
class Clutch:
    """A clutch joining members ``a`` and ``b`` (canonical order: nodes, then shafts, then ground)."""

    a: str
    b: str

    @property
    def term(self) -> str:
        return f"{self.a}-{self.b}"

    @property
    def is_brake(self) -> bool:
        return self.b == GROUND

    def __str__(self) -> str:
        return self.term


@dataclass(frozen=True)
class Topology:
    """Permanent connections (design-code rows, plain PGs) plus clutches; build with :meth:`parse`."""

    rows: tuple[str, ...]  # engine, output, MG1, MG2 (one character per PG; MG2 row "" when on the output)
    mg2_on_output: bool
    clutches: tuple[Clutch, ...]

    # ------------------------------------------------------------ parsing / printing
    @classmethod
    def parse(cls, code: str, clutches=(), max_clutches: int = MAX_CLUTCHES) -> "Topology":
        """Parse a code (as :meth:`Design.parse`, Rule 2 left to the modes) and ``A-B`` clutch terms.

        Raise :class:`DesignCodeError` with one line naming the bad term and what is allowed.
        """
        if not isinstance(code, str) or not code.strip():
            raise DesignCodeError("design code is empty; expected groups like 'C0 0C S0 RS'")
        tokens = code.split()
        if tokens[-1].startswith("/"):
            raise DesignCodeError(f"design code {code!r}: clutched topologies take plain PGs only (no kinds token)")
        if len(tokens) != 4:
            raise DesignCodeError(
                f"design code {code!r} has {len(tokens)} group(s); a clutched topology needs exactly 4 "
                "(engine, output, MG1, MG2 or 'out'), e.g. 'C0 0C S0 RS'"
            )
        mg2_on_output = tokens[3].lower() == MG2_ON_OUTPUT
        rows = [t.upper() for t in tokens[:3]] + (["" ] if mg2_on_output else [tokens[3].upper()])
        if any(t.lower() == MG2_ON_OUTPUT for t in tokens[:3]):
            raise DesignCodeError(f"design code {code!r}: 'out' is allowed only as the 4th (MG2) group")
        widths = {len(r) for r in rows if r}
        if len(widths) != 1:
            raise DesignCodeError(f"design code {code!r}: groups have different lengths {sorted(widths)}; every group needs one character per PG")
        n_pgs = widths.pop()
        for label, row in zip(SHAFTS, rows):
            bad = sorted(set(row) - set("CRS0"))
            if bad:
                hint = " (use the digit 0, not the letter O)" if "O" in bad else ""
                raise DesignCodeError(f"design code {code!r}: group {label} has {''.join(bad)!r}; allowed characters are C, R, S, 0{hint}")
        for j in range(n_pgs):
            for node in NODES:
                on = [label for label, row in zip(SHAFTS, rows) if row and row[j] == node]
                if len(on) > 1:
                    raise DesignCodeError(f"design code {code!r}: {node}{j + 1} is on {len(on)} shafts ({', '.join(on)}); a gear node sits on one shaft only")
        topo = cls(tuple(rows), mg2_on_output, ())
        parsed = [topo._parse_clutch(term) for term in clutches]
        if len(parsed) > max_clutches:
            raise DesignCodeError(f"{len(parsed)} clutches given; at most {max_clutches} allowed (2^{max_clutches} clutch states)")
        seen: dict[Clutch, str] = {}
        for term, clutch in zip(clutches, parsed):
            if clutch in seen:
                raise DesignCodeError(f"--clutch {term!r}: the same clutch as {seen[clutch]!r}; give each clutch once")
            seen[clutch] = term
        topo = cls(tuple(rows), mg2_on_output, tuple(sorted(parsed, key=topo._clutch_key)))
        topo._check_connected(code)
        return topo

    def _parse_clutch(self, term) -> Clutch:
        """One ``A-B`` term. A node that sits on a shaft is written as that shaft (``R2-S1`` is
        ``R2-MG1`` when S1 is on MG1; MG2 is ``output`` for an ``out`` code): one topology, one text."""
        if not isinstance(term, str) or term.count("-") != 1:
            raise DesignCodeError(f"--clutch {term!r}: expected two members joined by '-', e.g. R2-G or R2-MG1")
        names = {m.lower(): m for m in self.members}
        ends = []
        for part in term.split("-"):
            member = names.get(part.strip().lower())
            if member is None:
                raise DesignCodeError(f"--clutch {term!r}: unknown member {part.strip()!r}; allowed: {' '.join(self.members)}")
            ends.append(member)
        if ends[0] == ends[1]:
            raise DesignCodeError(f"--clutch {term!r}: joins {ends[0]} to itself; a clutch joins two different members")
        shafts = [self._shaft_of(m) for m in ends]
        if shafts[0] == shafts[1]:
            raise DesignCodeError(
                f"--clutch {term!r}: {ends[0]} and {ends[1]} are already permanently connected (both on {shafts[0]}); "
                "a clutch must join members that can turn apart"
            )
        a, b = sorted(shafts, key=self.members.index)
        return Clutch(a, b)

    def _shaft_of(self, member: str) -> str:
        if member in SHAFTS:
            return "output" if member == "MG2" and self.mg2_on_output else member
        if member == GROUND:
            return member
        return self.node_shaft(member) or member

    def _clutch_key(self, c: Clutch):
        return (self.members.index(c.a), c.b != GROUND, self.members.index(c.b))

    def _check_connected(self, code: str) -> None:
        clutched = {m for c in self.clutches for m in (c.a, c.b)}
        for i, label in enumerate(SHAFTS):
            if label == "MG2" and self.mg2_on_output:
                continue
            if set(self.rows[i]) <= {"0"} and label not in clutched:
                raise DesignCodeError(f"design code {code!r}: {label} sits on no gear node and carries no clutch")
        for j in range(self.n_pgs):
            linked = sum(any(r and r[j] == n for r in self.rows) or f"{n}{j + 1}" in clutched for n in NODES)
            if linked < 2:
                raise DesignCodeError(f"design code {code!r}: PG{j + 1} has {linked} node(s) on a shaft or clutch; it needs at least 2")

    @property
    def code(self) -> str:
        """The design code of the permanent connections, canonical."""
        groups = list(self.rows[:3]) + [MG2_ON_OUTPUT if self.mg2_on_output else self.rows[3]]
        return " ".join(groups)

    @property
    def text(self) -> str:
        """The canonical command-line form: quoted code then one ``--clutch`` per clutch."""
        return " ".join([f'"{self.code}"', *(f"--clutch {c.term}" for c in self.clutches)])

    def __str__(self) -> str:
        return self.text

    # ------------------------------------------------------------ structure
    @property
    def n_pgs(self) -> int:
        return len(self.rows[0])

    @property
    def nodes(self) -> tuple[str, ...]:
        return tuple(f"{n}{j + 1}" for j in range(self.n_pgs) for n in PG_NODE_ORDER)

    @property
    def members(self) -> tuple[str, ...]:
        return (*self.nodes, *SHAFTS, GROUND)

    def node_shaft(self, node: str) -> str | None:
        j = int(node[1:]) - 1
        for label, row in zip(SHAFTS, self.rows):
            if row and row[j] == node[0]:
                return label
        return None

    def permanent_edges(self) -> list[tuple[str, str]]:
        """Node-to-shaft connections of the code, MG2-output for 'out', and ground for a node on no
        shaft that carries no clutch (a clutched node floats when its clutches are open)."""
        clutched = {m for c in self.clutches for m in (c.a, c.b)}
        edges = []
        for node in self.nodes:
            shaft = self.node_shaft(node)
            if shaft is not None:
                edges.append((node, shaft))
            elif node not in clutched:
                edges.append((node, GROUND))
        if self.mg2_on_output:
            edges.append(("MG2", "output"))
        return edges

    def states(self) -> list[tuple[Clutch, ...]]:
        """Every clutch state (2^k), as the tuple of engaged clutches, none engaged first."""
        out = []
        for n in range(len(self.clutches) + 1):
            out.extend(itertools.combinations(self.clutches, n))
        return out

    def _engaged(self, engaged) -> tuple[Clutch, ...]:
        """Clutches (objects or ``A-B`` terms) in canonical order; each must be a clutch of this topology."""
        wanted = {c if isinstance(c, Clutch) else self._parse_clutch(c) for c in engaged}
        unknown = wanted - set(self.clutches)
        if unknown:
            raise DesignCodeError(f"engaged clutch {sorted(c.term for c in unknown)} is not a clutch of {self.text}")
        return tuple(c for c in self.clutches if c in wanted)

    def mg_swapped(self) -> "Topology":
        """The MG-relabelled twin: MG1 and MG2 exchange their connections and clutches."""
        if self.mg2_on_output:
            raise DesignCodeError("mg_swapped() needs MG2 on its own shaft")
        rows = (self.rows[0], self.rows[1], self.rows[3], self.rows[2])
        swap = {"MG1": "MG2", "MG2": "MG1"}
        base = Topology(rows, False, ())
        clutches = [base._parse_clutch(f"{swap.get(c.a, c.a)}-{swap.get(c.b, c.b)}") for c in self.clutches]
        return Topology(rows, False, tuple(sorted(clutches, key=base._clutch_key)))

    # ------------------------------------------------------------ kinematics
    def speeds(self, engaged, ratios) -> dict[str, list[Fraction]]:
        """Every member's speed as a linear function of the mode's free speeds, exact.

        Members joined by permanent connections or ``engaged`` clutches are one shaft (union-find);
        ground is at rest. Unknowns: one speed per other shaft. Equations: one Willis equation per
        PG, (R+S)ω_C − Rω_R − Sω_S = 0 -- the Rule 3 node coefficients of Dᵀ Ω = 0 -- with R = K,
        S = 1. Returns member -> coefficient vector over a basis of the solutions.
        """
        comp = _components(self.members, self.permanent_edges() + [(c.a, c.b) for c in engaged])
        ground = comp[GROUND]
        reps = sorted({r for r in comp.values() if r != ground}, key=self.members.index)
        col = {r: i for i, r in enumerate(reps)}
        rows = []
        for j, k in enumerate(_ratios(ratios, self.n_pgs)):
            row = [Fraction(0)] * len(reps)
            for node, coefficient in (("C", k + 1), ("R", -k), ("S", Fraction(-1))):
                rep = comp[f"{node}{j + 1}"]
                if rep != ground:
                    row[col[rep]] += coefficient
            rows.append(row)
        basis = nullspace(rows, len(reps))
        zero = [Fraction(0)] * len(basis)
        return {m: zero if comp[m] == ground else [v[col[comp[m]]] for v in basis] for m in self.members}

    def mode(self, engaged=(), ratios=(2, 2)) -> "Mode":
        """The mode of one clutch state at gear ratios K (see :func:`classify`)."""
        return classify(self, self._engaged(engaged), ratios)

    def modes(self, ratios=(2, 2)) -> list["Mode"]:
        """Every mode (2^k clutch states), none engaged first."""
        return [classify(self, state, ratios) for state in self.states()]


def _ratios(ratios, n_pgs: int) -> list[Fraction]:
    ratios = list(ratios)
    if len(ratios) < n_pgs:
        raise DesignCodeError(f"{n_pgs} PG(s) need {n_pgs} gear ratios K, got {len(ratios)}")
    out = []
    for j, k in enumerate(ratios[:n_pgs]):
        value = Fraction(str(k)) if isinstance(k, float) else Fraction(k)
        if value <= 0:
            raise DesignCodeError(f"gear ratio K{j + 1} = {k} must be > 0")
        out.append(value)
    return out


def _components(members, edges) -> dict[str, str]:
    """Union-find: member -> representative of its connected set."""
    parent = {m: m for m in members}

    def find(m):
        while parent[m] != m:
            parent[m] = parent[parent[m]]
            m = parent[m]
        return m

    for a, b in edges:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb, key=list(members).index)] = min(ra, rb, key=list(members).index)
    return {m: find(m) for m in members}


# ---------------------------------------------------------------------------- modes
@dataclass(frozen=True)
class Mode:
    """One clutch state of a topology, classified; values exact at ``ratios``."""

    engaged: tuple[str, ...]
    cls: str
    dof: int
    design: str | None
    ratio: Fraction | None = None  # fixed gear: ω_e/ω_out
    mp_mg1: Fraction | None = None
    mp_mg2: Fraction | None = None
    mgs: int = 0  # MGs coupled to the output
    alpha: Fraction | None = None
    beta: Fraction | None = None
    why: str = ""

    @property
    def mps(self) -> list[Fraction]:
        return [v for v in (self.mp_mg1, self.mp_mg2) if v is not None]

    def to_dict(self) -> dict:
        """The ``modes --json`` record: engaged terms, class, dof, design code, ratio and MPs as exact strings."""
        return {
            "engaged": list(self.engaged),
            "class": self.cls,
            "dof": self.dof,
            "design": self.design,
            "ratio": None if self.ratio is None else str(self.ratio),
            "mps": [str(v) for v in self.mps],
            "mp_mg1": None if self.mp_mg1 is None else str(self.mp_mg1),
            "mp_mg2": None if self.mp_mg2 is None else str(self.mp_mg2),
            "mgs": self.mgs,
            "note": self.why,
        }


def classify(topo: Topology, engaged: tuple[Clutch, ...], ratios) -> Mode:
    """Build the mode of one clutch state and classify it (module docstring; Rules 1-5, Eq. 4.8, App. B)."""
    members = topo.members
    speed = topo.speeds(engaged, ratios)  # each member's speed as a functional on the mode
    comp = _components(members, topo.permanent_edges() + [(c.a, c.b) for c in engaged])
    terms = tuple(c.term for c in engaged)
    design = _mode_design(topo, comp)
    pieces = _pieces(topo, comp)
    E, O = speed["engine"], speed["output"]

    def zero(v):
        return not any(v)

    def mode(cls, dof, **kw):
        return Mode(terms, cls, dof, design, **kw)

    if zero(O):
        return mode("locked", 0, why="the output cannot turn")
    drivable = [speed[s] for s in ("engine", "MG1", "MG2") if not zero(speed[s])]
    if rank(drivable + [O]) > rank(drivable):
        return mode("neutral", rank([speed[m] for m in members]), why="the output is not determined by engine, MG1, MG2")
    piece_out = pieces.get(comp["output"])
    in_out = [m for m in SHAFTS if pieces.get(comp[m]) == piece_out and not zero(speed[m])]
    dof = rank([speed[m] for m in in_out])
    if dof > 2:
        return mode("neutral", dof, why="the output's linkage has more than two DOF")
    mgs = sum(m in in_out for m in ("MG1", "MG2"))
    if "engine" not in in_out:
        if zero(E):
            return mode("ev", dof, mgs=mgs, why="the engine stands still")
        piece_e = pieces.get(comp["engine"])
        if any(pieces.get(comp[m]) == piece_e and not zero(speed[m]) for m in ("MG1", "MG2")):
            return mode("series", dof, mgs=mgs, why="the engine drives an MG, not the output")
        return mode("ev", dof, mgs=mgs, why="the engine has no link to the output")
    ratio = solve_combination(E, [O])
    if ratio is not None:
        return mode("fixed_gear", dof, ratio=ratio[0], mgs=mgs)
    # two DOF, engine and output independent: Eq. (4.8), ω_MGi = N[i,0] ω_e + N[i,1] ω_out
    N = []
    for m in ("MG1", "MG2"):
        coeffs = solve_combination(speed[m], [E, O]) if m in in_out else None
        N.append(coeffs if coeffs is not None else [Fraction(0), Fraction(0)])
    mps = [None if a == 0 else -b / a for a, b in N]
    levers = [None if a + b == 0 else a / (a + b) for a, b in N]  # Appendix B (B.2)-(B.3), as model.lever_lengths
    name = classify_split(*levers).replace("-", "_") if mgs == 2 else "one_mg_split"
    return mode(name, dof, mp_mg1=mps[0], mp_mg2=mps[1], mgs=mgs, alpha=levers[0], beta=levers[1])


def _pieces(topo: Topology, comp: dict[str, str]) -> dict[str, int]:
    """Rule 5 on the shafts of a mode: which non-ground shafts are coupled through the gears.

    A PG couples the shafts its nodes sit on (a shaft holding all three nodes of a PG locks it: no
    coupling). A free-rolling shaft (no power source, vehicle or ground) on only one remaining PG
    forces that PG's force to zero (its row of D gives F_j = 0), so the PG is dropped; repeat.
    Returns shaft representative -> piece number, for every non-ground shaft.
    """
    ground = comp[GROUND]
    reps = sorted({comp[m] for m in topo.members if comp[m] != ground}, key=topo.members.index)
    touch: dict[int, set[str]] = {}
    for j in range(topo.n_pgs):
        counts: dict[str, int] = {}
        for n in NODES:
            rep = comp[f"{n}{j + 1}"]
            counts[rep] = counts.get(rep, 0) + 1
        touch[j] = {r for r, c in counts.items() if r != ground and c < 3}
    free = {r for r in reps if not any(comp[s] == r for s in SHAFTS)}
    alive = set(touch)
    changed = True
    while changed:
        changed = False
        for j in sorted(alive):
            if any(r in free and sum(r in touch[i] for i in alive) == 1 for r in touch[j]):
                alive.discard(j)
                changed = True
                break
    edges = []
    for j in sorted(alive):
        group = sorted(touch[j], key=topo.members.index)
        edges.extend((group[0], r) for r in group[1:])
    joined = _components(reps, edges)
    return {r: reps.index(joined[r]) for r in reps}


def _mode_design(topo: Topology, comp: dict[str, str]) -> str | None:
    """The mode's own design code (Rules 1-4) when it has one: the four shafts apart (MG2 may share
    the output: ``out``), no shaft holding two nodes of one PG, no free-rolling shaft, and the result
    validated by :meth:`Design.validate`; otherwise None."""
    ground = comp[GROUND]
    shaft_reps = [comp[s] for s in SHAFTS]
    if ground in shaft_reps:
        return None
    mg2_out = shaft_reps[3] == shaft_reps[1]
    main = shaft_reps[:3] if mg2_out else shaft_reps
    if len(set(main)) != len(main) or (not mg2_out and len(set(shaft_reps)) != 4):
        return None
    on_shafts = set(shaft_reps)
    rows = []
    for rep in main:
        row = ""
        for j in range(topo.n_pgs):
            here = [n for n in NODES if comp[f"{n}{j + 1}"] == rep]
            if len(here) > 1:
                return None
            row += here[0] if here else "0"
        rows.append(row)
    for node in topo.nodes:
        if comp[node] not in on_shafts and comp[node] != ground:
            return None  # a free-rolling shaft: not a two-PG design code
    design = Design(tuple(rows), mg2_out, ())
    try:
        design.validate()
    except DesignCodeError:
        return None
    return design.code


# ---------------------------------------------------------------------------- mode shifts
@dataclass(frozen=True)
class Shift:
    """A change of clutch state ``before`` -> ``after`` and whether it can be synchronous."""

    before: tuple[str, ...]
    after: tuple[str, ...]
    synchronous: bool
    ratio: Fraction | None  # ω_e/ω_out at the shift point; None when any ratio works or no shift exists
    changes: int  # clutches engaged or released
    why: str = ""


def shift(topo: Topology, before, after, ratios=(2, 2), engine_runs: bool = True) -> Shift:
    """Can the state ``before`` change to ``after`` without slip (thesis section 4.3, Fig. 2.14)?

    A clutch that engages must join members already turning together; released clutches impose
    nothing. So the shift points are the speeds both modes allow: the solutions of both modes'
    constraints together. The shift is synchronous when such a point has the output turning and,
    if ``engine_runs`` (both modes use the engine), the engine turning too -- Fig. 4.7a's shift,
    which needs the engine at standstill, is not. ``ratio`` is ω_e/ω_out there when it is fixed.
    """
    before, after = topo._engaged(before), topo._engaged(after)
    speed = topo.speeds(tuple(set(before) | set(after)), ratios)  # the points both modes allow
    E, O = speed["engine"], speed["output"]
    terms = (tuple(c.term for c in before), tuple(c.term for c in after))
    changes = len(set(before) ^ set(after))
    if not any(O):
        return Shift(*terms, False, None, changes, "the joining members turn together only with the output at rest")
    if engine_runs and not any(E):
        return Shift(*terms, False, None, changes, "the joining members turn together only with the engine at rest")
    ratio = solve_combination(E, [O]) if any(E) else None
    if any(E) and ratio is None:
        return Shift(*terms, True, None, changes, "synchronous at any engine/output ratio")
    value = ratio[0] if ratio is not None else Fraction(0)
    return Shift(*terms, True, value, changes, f"synchronous at w_e/w_out = {value}")
