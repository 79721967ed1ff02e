"""Known clutched products: every clutch state of their topologies, classified (issue 15, item 3).

Sources for the topologies (checked against the thesis where it describes them):
- GM/Allison two-mode (Holmes et al., 2003; thesis section 2.4, Eqs. 2.29-2.31): engine on C1,
  output on C2, MG1 on S1, MG2 on R1 and S2; CL1 grounds R2 (input split), CL2 locks R2 to S1,
  i.e. to MG1 (compound split). Both engaged: a fixed gear.
- Timken two-mode (Ai and Mohr, 2004; thesis section 3.3.1, Eqs. 3.18-3.19): engine on R1, output
  on C1 and C2, MG1 on S1, MG2 on S2; CL1 grounds R2, CL2 locks R2 to S1 (MG1).
- Toyota THS (Hermance, 1999; thesis Eq. 2.21, Appendix B Eq. B.5): engine on C, MG1 on S, ring and
  MG2 on the output; 30/78 teeth; no clutch.
- Chevrolet Volt gen 1 (GM Voltec 4ET50, public descriptions, e.g. Miller et al., SAE 2011-01-0887):
  one PG; traction motor (MG2) on the sun, output on the carrier; the ring is held by clutch C1 or
  joined to the generator (MG1) by C2; C3 joins the generator to the engine. Modes: one-motor EV
  (C1), two-motor EV (C2), series range extension (C1 + C3), combined/output-split (C2 + C3).
"""

from fractions import Fraction

import pytest
import sympy as sp

from splitsearch.design.clutch import Topology, shift
from splitsearch.design.codes import Design
from splitsearch.design.model import analyze_mode


def table(topology, ratios=(2, 2)):
    return {" ".join(m.engaged): m for m in topology.modes(ratios)}


def test_gm_two_mode_input_compound_and_fixed_gear_eqs_2_29_2_31():
    gm = Topology.parse("C0 0C S0 RS", ["R2-G", "R2-MG1"])
    modes = table(gm)
    assert set(modes) == {"", "R2-G", "R2-MG1", "R2-G R2-MG1"}
    assert (modes["R2-G"].cls, modes["R2-G"].design) == ("input_split", "C0 0C S0 RS")  # Eq. (2.29)
    assert (modes["R2-MG1"].cls, modes["R2-MG1"].design) == ("compound_split", "C0 0C SR RS")  # Eq. (2.31)
    # by hand at K = 2: R2 = S1 = 0, so 3 w_C2 = w_S2, w_R1 = w_S2 and 3 w_e = 2 w_R1: w_e = 2 w_out
    assert (modes["R2-G R2-MG1"].cls, modes["R2-G R2-MG1"].ratio, modes["R2-G R2-MG1"].dof) == ("fixed_gear", 2, 1)
    assert modes[""].cls == "neutral"  # both clutches open: R2 floats, PG2 carries no torque
    # the exact MPs equal the existing Eq. (4.8) analysis of the modes' own designs
    for key in ("R2-G", "R2-MG1"):
        ref = analyze_mode(Design.parse(modes[key].design), [2, 2])
        assert sorted(modes[key].mps) == sorted(Fraction(int(v.p), int(v.q)) for v in ref.mechanical_points)
    # synchronous shift of Fig. 2.14: at MG1 standstill of mode 1, i.e. w_e/w_out = its MP 2
    s = shift(gm, ["R2-G"], ["R2-MG1"], (2, 2))
    assert s.synchronous and s.ratio == 2 == modes["R2-G"].mp_mg1 and s.changes == 2


def test_timken_two_mode_eqs_3_18_3_19():
    timken = Topology.parse("R0 CC S0 0S", ["R2-G", "R2-S1"])  # CL2 locks R2 to S1 (MG1's node)
    assert timken.text == '"R0 CC S0 0S" --clutch R2-G --clutch R2-MG1'
    modes = table(timken)
    assert (modes["R2-G"].cls, modes["R2-G"].design) == ("input_split", "R0 CC S0 0S")
    assert (modes["R2-MG1"].cls, modes["R2-MG1"].design) == ("compound_split", "R0 CC SR 0S")
    assert modes["R2-MG1"].mps == [Fraction(3, 2), Fraction(3, 4)]
    assert (modes["R2-G R2-MG1"].cls, modes["R2-G R2-MG1"].ratio) == ("fixed_gear", Fraction(3, 2))  # 3 w_out = 2 w_e
    # both open: PG2 carries nothing, MG2 is decoupled; engine, output and MG1 on PG1 alone
    assert (modes[""].cls, modes[""].mgs, modes[""].mp_mg1) == ("one_mg_split", 1, Fraction(3, 2))


def test_prius_ths_one_input_split_mode_eq_b_5():
    ths = Topology.parse("C R S out")
    (mode,) = ths.modes([Fraction(78, 30)])
    assert (mode.cls, mode.design, mode.engaged) == ("input_split", "C R S out", ())
    assert mode.alpha == Fraction(18, 5)  # (30 + 78) / 30 = 3.6, Eq. (B.5)
    assert mode.mps == [Fraction(13, 18)]  # MG1 at rest: (K + 1) w_e = K w_out
    assert analyze_mode(Design.parse("C R S out"), [78 / 30]).mp_mg1 == sp.Rational(13, 18)


def test_volt_gen1_four_modes():
    volt = Topology.parse("0 C 0 S", ["R1-G", "R1-MG1", "engine-MG1"])
    modes = table(volt)
    assert (modes["R1-G"].cls, modes["R1-G"].mgs) == ("ev", 1)  # one-motor EV
    assert (modes["R1-MG1"].cls, modes["R1-MG1"].mgs) == ("ev", 2)  # two-motor EV
    assert (modes["R1-G engine-MG1"].cls, modes["R1-G engine-MG1"].mgs) == ("series", 1)
    split = modes["R1-MG1 engine-MG1"]
    # MG1 turns with the engine: lever length 1 (Appendix B), an output split; MG2 (sun) at rest
    # when the ring (engine) and carrier satisfy (K + 1) w_out = K w_e: w_e/w_out = 3/2 at K = 2
    assert (split.cls, split.alpha, split.mp_mg2, split.design) == ("output_split", 1, Fraction(3, 2), None)
    assert modes[""].cls == "neutral" and modes["engine-MG1"].cls == "neutral"
    assert modes["R1-G R1-MG1 engine-MG1"].cls == "ev"  # the engine is held
    # EV two-motor -> combined: engaging engine-MG1 needs the engine at MG1's speed (engine start)
    assert shift(volt, ["R1-MG1"], ["R1-MG1", "engine-MG1"], (2,), engine_runs=False).synchronous


@pytest.mark.parametrize("k", [Fraction(7, 3), Fraction(83, 37)])
def test_volt_output_split_mp_follows_the_willis_equation(k):
    split = Topology.parse("0 C 0 S", ["R1-G", "R1-MG1", "engine-MG1"]).mode(["R1-MG1", "engine-MG1"], [k])
    assert split.mp_mg2 == (k + 1) / k


@pytest.mark.parametrize(
    "name, classes",
    [
        ("gm_two_mode", ["neutral", "input_split", "compound_split", "fixed_gear"]),
        ("timken_two_mode", ["one_mg_split", "input_split", "compound_split", "fixed_gear"]),
        ("prius_ths", ["input_split"]),
        ("volt_gen1", ["neutral", "ev", "ev", "neutral", "ev", "series", "output_split", "ev"]),
    ],
)
def test_shipped_topology_files(name, classes):
    from splitsearch.study.clutches import describe_modes, load_topology

    topo, ratios, spec = load_topology(f"configs/topologies/{name}.toml")
    assert topo == Topology.parse(spec.code, spec.clutches) and spec.source
    assert [r["class"] for r in describe_modes(topo, ratios)] == classes
