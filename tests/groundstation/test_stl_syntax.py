"""Parser, printer and grounding: round trips, precedence, positioned errors."""

import re

import numpy as np
import pytest

from groundstation.stl import (
    And, Box, Compare, Distance, Eventually, F, Forall, G, Implies, InSet, Not, Or,
    STLSyntaxError, Spec, SpecError, Until, parse, to_text,
)
from tests.groundstation.stl_random import random_formula


def test_parses_every_construct():
    f = parse("forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)")
    assert f == Forall(("d",), And((G(0, 6, Not(InSet("d", "unsafe"))), F(0, 6, InSet("d", "goal")))))
    assert parse("x.z >= 0.5") == Compare("x", "z", ">=", 0.5)
    assert parse("dist(d1, d2) >= 0.2") == Distance("d1", "d2", ">=", 0.2)
    assert parse("a in A U[1,2] b in B") == Until(1.0, 2.0, InSet("a", "A"), InSet("b", "B"))
    assert parse("a in A -> b in B -> c in C") == Implies(
        InSet("a", "A"), Implies(InSet("b", "B"), InSet("c", "C")))
    assert parse("a in A | b in B & c in C") == Or((InSet("a", "A"), And((InSet("b", "B"), InSet("c", "C")))))
    assert parse("true & !false").args[0].value is True
    assert parse("forall d, e: G[0,1] dist(d, e) >= 0.2").variables == ("d", "e")
    assert parse("x.z < -1e-3 # comment\n").value == -1e-3


def test_precedence_temporal_binds_tighter_than_and():
    assert parse("G[0,1] a in A & b in B") == And((G(0, 1, InSet("a", "A")), InSet("b", "B")))


def test_printer_round_trips_random_formulas():
    rng = np.random.default_rng(7)
    for _ in range(500):
        f = random_formula(rng, depth=4)
        assert parse(to_text(f)) == f, to_text(f)


def test_builder_operators():
    a, b = InSet("x", "A"), InSet("x", "B")
    assert (a & b) == And((a, b)) and (a | b) == Or((a, b))
    assert ~a == Not(a) and (a >> b) == Implies(a, b)


@pytest.mark.parametrize("text, line, column, words", [
    ("G[0,6] (x in A & ", 1, 18, "expected a formula"),
    ("G x in A", 1, 3, "bounded interval"),
    ("F[3,1] x in A", 1, 2, "reversed"),
    ("x in A &\n  y >= 2", 2, 5, "after signal 'y'"),
    ("x.z >= foo", 1, 8, "a value (a number)"),
    ("x in A $", 1, 8, "unexpected character"),
    ("(x in A", 1, 8, "expected ')'"),
    ("forall d, d: d in A", 1, 1, "must differ"),
])
def test_syntax_errors_name_position_and_expectation(text, line, column, words):
    with pytest.raises(STLSyntaxError) as e:
        parse(text)
    assert (e.value.line, e.value.column) == (line, column)
    assert words in str(e.value)


SETS = {"A": Box([0, 0], [1, 1])}


@pytest.mark.parametrize("text, words", [
    ("x in Nope", "unknown set 'Nope'"),
    ("y in A", "unknown signal 'y'"),
    ("x.q >= 1", "no component 'q'"),
    ("G[0,0.25] x in A", "not a multiple of the sample period"),
    ("forall x: x in A", "shadows"),
    ("dist(x, x) >= 1", "with itself"),
])
def test_grounding_errors_are_clear(text, words):
    with pytest.raises(SpecError) as e:
        Spec.build(text, signals={"x": ("x", "y")}, sets=SETS, period=0.5)
    assert words in str(e.value) and "line 1" in str(e.value)


def test_forall_expands_over_drones_and_pairs():
    spec = Spec.build("forall d, e: G[0,1] dist(d, e) >= 0.2", signals=["d1", "d2", "d3"], period=1.0)
    pairs = [(g.arg.a, g.arg.b) for g in spec.formula.args]
    assert pairs == [("d1", "d2"), ("d1", "d3"), ("d2", "d3")]
    spec = Spec.build("forall d: d.z >= 0.5", signals=["d1", "d2"], period=1.0)
    assert [c.signal for c in spec.formula.args] == ["d1", "d2"]


def test_constants_fold():
    s = Spec.build("true U[0,2] x.x >= 0 & (false | x.y >= 1) & G[0,1] true",
                   signals={"x": ("x", "y")}, period=1.0)
    assert s.formula == And((Eventually(0.0, 2.0, Compare("x", "x", ">=", 0.0)), Compare("x", "y", ">=", 1.0)))


def test_horizon():
    assert parse("G[0,2] F[2,4] x in A").horizon() == 6
    spec = Spec.build("G[0,2] F[2,4] x in A", signals={"x": ("x", "y")}, sets=SETS, period=0.5)
    assert spec.horizon_steps == 12


def test_signals_are_renamed_everywhere_and_alike_formulas_share_a_template():
    from groundstation.stl.syntax import is_temporal, rename_signals, signal_template

    f = parse("G[0,6] (dist(d1, d5) >= 0.2 & !(d1 in A) | d5.z >= 1) U[0,2] d7 in A")
    g = rename_signals(f, {"d1": "a", "d7": "c"})
    assert to_text(g) == to_text(f).replace("d1", "a").replace("d7", "c")
    template, names = signal_template(f)
    assert names == ("d1", "d5", "d7") and rename_signals(template, {"#0": "d1", "#1": "d5", "#2": "d7"}) == f
    assert signal_template(parse("G[0,6] dist(d2, d9) >= 0.2"))[0] == signal_template(
        parse("G[0,6] dist(d1, d5) >= 0.2"))[0]
    assert signal_template(parse("G[0,6] dist(d2, d9) >= 0.3"))[0] != signal_template(
        parse("G[0,6] dist(d1, d5) >= 0.2"))[0]
    assert is_temporal(f) and not is_temporal(parse("dist(a, b) >= 1 | !(a in A)"))


@pytest.mark.parametrize("text, words", [
    ("(" * 110 + "true" + ")" * 110, "nests deeper than 50 operators"),
    ("!" * 2000 + "true", "nests deeper than 50 operators"),
    ("G[0,1] " * 60 + "x.z >= 1", "nests deeper than 50 operators"),
    ("x.z >= 0 U[0,1] " * 60 + "x.z >= 1", "nests deeper than 50 operators"),
    ("G[0,1] x.z >= 1 &\n", "line 2, column 1: expected a formula, found end of input"),
    ("F[0,1e400] x.z >= 1", "the interval end: 1e400 is too large for a number"),
    ("x.z >= -1e999", "a value: -1e999 is too large"),
    ("x.z >= 1 $", "unexpected character '$'"),
])
def test_hostile_formulas_get_a_positioned_error_not_a_crash(text, words):
    with pytest.raises(STLSyntaxError, match=re.escape(words)):
        parse(text)


def test_a_huge_formula_is_refused_by_size_and_a_long_one_parses_in_linear_time():
    from groundstation.stl.parser import MAX_TEXT_CHARS

    with pytest.raises(STLSyntaxError, match="MAX_TEXT_CHARS"):
        parse("x.z >= 1 & " * (MAX_TEXT_CHARS // 11 + 1) + "true")
    f = parse(" & ".join(f"x.z >= {i}" for i in range(20000)))  # flat: no recursion per term
    assert len(f.args) == 20000


def test_the_sets_to_visit_and_to_avoid_are_told_apart_by_their_negations():
    f = parse("G[0,9] !(d in wall) & F[0,5] (d in drop) & ((d in gate) -> F[0,2] (d in base)) "
              "& !(!(d in roof)) & G[0,9] F[0,3] (d in drop)")
    from groundstation.stl.syntax import sets_to_avoid, sets_to_visit

    assert sets_to_visit(f) == ["drop", "base", "roof"]
    assert sets_to_avoid(f) == ["wall", "gate"]
