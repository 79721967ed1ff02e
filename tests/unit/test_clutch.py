"""Clutched topologies (splitsearch.design.clutch): parsing, printing, modes, shifts."""

from fractions import Fraction

import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from splitsearch.design.clutch import Topology, shift
from splitsearch.design.exact import nullspace
from splitsearch.design.codes import Design
from splitsearch.design.model import analyze_mode
from splitsearch.errors import DesignCodeError
from splitsearch.screen.mode_shift import second_modes


# ---------------------------------------------------------------- parsing and printing
def test_canonical_printing_orders_ends_and_clutches_and_names_shafts():
    a = Topology.parse("c0 0c s0 rs", ["mg1-r2", "g-R2"])
    b = Topology.parse("C0 0C S0 RS", ["R2-G", "R2-S1"])  # S1 sits on MG1: the same clutch
    assert a == b and a.text == '"C0 0C S0 RS" --clutch R2-G --clutch R2-MG1'
    assert Topology.parse(*_split(a.text)) == a  # the printed form parses back to the same topology


def _split(text):
    code, rest = text[1:].split('"', 1)
    return code, rest.replace("--clutch", "").split()


@pytest.mark.parametrize(
    "code, clutches, words",
    [
        ("C0 0C S0 RS", ["R2-X1"], "unknown member 'X1'; allowed: S1 C1 R1 S2 C2 R2 engine output MG1 MG2 G"),
        ("C0 0C S0 RS", ["R2-R2"], "joins R2 to itself"),
        ("C0 0C S0 RS", ["C1-engine"], "already permanently connected (both on engine)"),
        ("C0 0C S0 RS", ["C1-C2", "S1-MG1"], "already permanently connected (both on MG1)"),
        ("C R S out", ["R1-MG2"], "already permanently connected (both on output)"),
        ("C0 0C S0 RS", ["R2-G", "G-R2"], "the same clutch as 'R2-G'"),
        ("C0 0C S0 RS", ["R2G"], "expected two members joined by '-'"),
        ("C0 0C S0 RS", ["R2-G", "R2-MG1", "R2-engine", "R2-output", "engine-G", "MG1-G", "engine-MG1"], "7 clutches given; at most 6"),
        ("C0 0C S0 RS /pp", [], "plain PGs only"),
        ("C0 0C S0", [], "needs exactly 4"),
        ("C0 CC S0 RS", [], "C1 is on 2 shafts"),
        ("0 C 0 S", ["R1-G"], "engine sits on no gear node and carries no clutch"),
        ("C0 0C S0 R0", [], "PG2 has 1 node(s) on a shaft or clutch"),
    ],
)
def test_bad_topologies_raise_one_line(code, clutches, words):
    with pytest.raises(DesignCodeError) as err:
        Topology.parse(code, clutches)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_too_many_clutches_limit_is_a_parameter():
    with pytest.raises(DesignCodeError, match="2 clutches given; at most 1"):
        Topology.parse("C0 0C S0 RS", ["R2-G", "R2-MG1"], max_clutches=1)


def test_states_are_all_2_to_the_k_subsets():
    volt = Topology.parse("0 C 0 S", ["R1-G", "R1-MG1", "engine-MG1"])
    states = volt.states()
    assert len(states) == 8 == len(set(states)) and states[0] == ()
    with pytest.raises(DesignCodeError, match="not a clutch of"):
        volt.mode(["R1-engine"])


def test_a_clutched_node_floats_an_unclutched_absent_node_is_grounded():
    # no clutch: R2 grounded, the design itself; with a brake left open R2 floats (PG2 idle)
    plain = Topology.parse("C0 0C S0 RS").modes()
    assert [(m.cls, m.design) for m in plain] == [("input_split", "C0 0C S0 RS")]
    braked = Topology.parse("C0 0C S0 RS", ["R2-G"]).modes()
    assert [m.cls for m in braked] == ["neutral", "input_split"]


# ---------------------------------------------------------------- modes
def test_exact_nullspace_small_case():
    basis = nullspace([[Fraction(3), Fraction(-2), Fraction(-1)]], 3)  # 3 w_C = 2 w_R + w_S
    assert basis == [[Fraction(2, 3), 1, 0], [Fraction(1, 3), 0, 1]]


def test_locked_when_the_output_is_held_and_ev_when_the_engine_is():
    topo = Topology.parse("C0 0C S0 RS", ["R2-G", "output-G", "engine-G"])
    assert topo.mode(["R2-G", "output-G"]).cls == "locked"
    ev = topo.mode(["R2-G", "engine-G"])
    assert (ev.cls, ev.mgs, ev.why) == ("ev", 2, "the engine stands still")


def test_base_designs_match_the_eq_4_8_analysis(passing_codes):
    """Every rank survivor with its grounded nodes left grounded is one mode whose split type,
    MPs and lever lengths equal splitsearch.design.model.analyze_mode (sympy) at K = (3, 7/4);
    every section-4.3 second mode, reached by a clutch, too."""
    ratios = [3, Fraction(7, 4)]
    for code in passing_codes[::6]:
        design = Design.parse(code)
        codes = [code] + [d.code for d, _ in second_modes(design)]
        for mode_code in codes[:2]:
            (mode,) = Topology.parse(mode_code).modes(ratios)
            ref = analyze_mode(Design.parse(mode_code), [3, sp.Rational(7, 4)])
            assert mode.design == mode_code
            assert mode.cls == ref.split_type.replace("-", "_"), mode_code
            assert [mode.mp_mg1, mode.mp_mg2] == [None if v is None else Fraction(int(v.p), int(v.q)) for v in (ref.mp_mg1, ref.mp_mg2)]
            assert [mode.alpha, mode.beta] == [None if v is None else Fraction(int(v.p), int(v.q)) for v in (ref.alpha, ref.beta)]


def _pg_swapped(topo: Topology) -> Topology:
    rows = [r[::-1] if r else r for r in topo.rows]
    rename = {f"{n}{a}": f"{n}{b}" for n in "CRS" for a, b in ((1, 2), (2, 1))}
    code = " ".join(rows[:3] + (["out"] if topo.mg2_on_output else [rows[3]]))
    return Topology.parse(code, [f"{rename.get(c.a, c.a)}-{rename.get(c.b, c.b)}" for c in topo.clutches])


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["C0 0C S0 RS", "R0 CC S0 0S", "C0 RR S0 0S", "S0 CC R0 0R", "CS RC S0 0R"]),
    st.lists(st.sampled_from(["R2-G", "R2-MG1", "R2-MG2", "R2-engine", "R2-output", "engine-G", "MG1-G", "engine-MG1", "S2-G", "C1-G"]),
             min_size=1, max_size=3, unique=True),
    st.fractions(min_value=Fraction(6, 5), max_value=5, max_denominator=9),
    st.fractions(min_value=Fraction(6, 5), max_value=5, max_denominator=9),
)
def test_relabelling_invariance(code, clutches, k1, k2):
    """Classes do not depend on the names: swapping MG1/MG2 swaps their MPs; swapping PG1/PG2
    (and their ratios) changes nothing."""
    try:
        topo = Topology.parse(code, clutches)
    except DesignCodeError:
        return  # e.g. a clutch duplicating a permanent connection of this code
    modes = topo.modes([k1, k2])
    twin = topo.mg_swapped().modes([k1, k2])
    pg = _pg_swapped(topo).modes([k2, k1])
    by_state = lambda ms, topo: {frozenset(m.engaged): m for m in ms}  # noqa: E731
    swap = {"MG1": "MG2", "MG2": "MG1"}
    for m in modes:
        t = next(x for x in twin if sorted(x.engaged) == sorted("-".join(sorted((swap.get(a, a), swap.get(b, b)), key=topo.mg_swapped().members.index)) for a, b in (e.split("-") for e in m.engaged)))
        assert (t.cls, t.dof, t.ratio, t.mgs) == (m.cls, m.dof, m.ratio, m.mgs)
        assert (t.mp_mg1, t.mp_mg2) == (m.mp_mg2, m.mp_mg1)
    assert sorted((m.cls, m.dof, m.ratio, tuple(sorted(m.mps))) for m in pg) == sorted((m.cls, m.dof, m.ratio, tuple(sorted(m.mps))) for m in modes)
    assert len(by_state(modes, topo)) == 2 ** len(topo.clutches)


def test_every_mode_speed_obeys_willis_and_the_clutches():
    """D^T Omega = 0 for every speed the mode allows, joined members equal, ground at rest."""
    topo = Topology.parse("C0 0C S0 RS", ["R2-G", "R2-MG1", "engine-MG2"])
    k = [Fraction(5, 2), Fraction(9, 4)]
    for state in topo.states():
        speed = topo.speeds(state, k)
        for n in range(len(speed["G"])):
            w = {m: v[n] for m, v in speed.items()}
            for j, kj in enumerate(k, start=1):
                assert (kj + 1) * w[f"C{j}"] - kj * w[f"R{j}"] - w[f"S{j}"] == 0
            for a, b in topo.permanent_edges() + [(c.a, c.b) for c in state]:
                assert w[a] == w[b]
            assert w["G"] == 0


# ---------------------------------------------------------------- shifts
def test_fig_4_7a_shift_needs_the_engine_at_rest_and_is_rejected():
    # Eq. (4.13)/(4.14) D_mode21: S2 joined to the engine; it was grounded in mode 1
    topo = Topology.parse("R0 CC S0 0R", ["S2-G", "S2-engine"])
    s = shift(topo, ["S2-G"], ["S2-engine"], (2, 2))
    assert not s.synchronous and "engine at rest" in s.why
    good = shift(Topology.parse("R0 CC S0 0R", ["S2-G", "S2-MG1"]), ["S2-G"], ["S2-MG1"], (2, 2))
    assert good.synchronous and good.ratio == Fraction(3, 2)  # MG1 at rest in mode 1: its MP (Eq. 4.15)
