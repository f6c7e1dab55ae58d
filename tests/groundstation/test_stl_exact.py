"""Exact robustness: hand-computed cases, batching, signals over time, explanations, traces."""

import numpy as np
import pytest

from groundstation.stl import Ball, Box, Polytope, Spec, set_from_dict
from groundstation.stl.exact import explain
from groundstation.stl.trace import TraceError, read_csv, write_csv


def test_dissertation_example_1_robustness_is_a_quarter():
    """Ex. 1: Unsafe1 = [-2,-1]×[1,2]; the point (-1.5, 0.75) decides, ρ = 0.25."""
    sets = {"Unsafe1": Box([-2, 1], [-1, 2]), "Unsafe2": Box([1, -2], [2, -1])}
    spec = Spec.build("G[0,4] !(p in Unsafe1) & G[0,4] !(p in Unsafe2)",
                      signals={"p": ("x", "y")}, sets=sets, period=1.0)
    trace = np.array([[-2.5, -1.0], [-2.0, 0.0], [-1.5, 0.75], [0.0, 0.5], [0.5, 0.0]])
    assert spec.robustness({"p": trace}) == pytest.approx(0.25)
    chain = explain(spec, {"p": trace})
    assert chain[-1].time_s == 2.0 and chain[-1].value == pytest.approx(-0.25)


def test_set_margins_are_signed_distances():
    box = Box([0, 0], [2, 1])
    assert box.margin(np.array([1.0, 0.5])) == pytest.approx(0.5)
    assert box.margin(np.array([3.0, 0.5])) == pytest.approx(-1.0)
    tri = Polytope([[-1, 0], [0, -1], [1, 1]], [0, 0, 1])   # x >= 0, y >= 0, x + y <= 1
    assert tri.margin(np.array([0.25, 0.25])) == pytest.approx(min(0.25, 0.5 / np.sqrt(2)))
    ball = Ball([0, 0, 0], 1.0)
    assert ball.margin(np.array([0, 0, 3.0])) == pytest.approx(-2.0)
    assert box.complement().margin(np.array([1.0, 0.5])) == pytest.approx(-0.5)
    assert set_from_dict({"ball": {"center": [0, 0], "radius": 1}, "complement": True}).margin(
        np.zeros(2)) == pytest.approx(-1.0)


@pytest.mark.parametrize("bad, words", [
    ({"box": {"min": [0, 0], "max": [0, 1]}}, "must exceed"),
    ({"box": {"min": [0, 0]}}, "missing the key 'max'"),
    ({"sphere": {}}, "unknown key"),
    ({"ball": {"center": [0, 0], "radius": -1}}, "positive"),
    ({"polytope": {"A": [[0, 0]], "b": [1]}}, "all-zero row"),
])
def test_bad_sets_are_rejected(bad, words):
    with pytest.raises(ValueError, match=words):
        set_from_dict(bad)


def test_until_and_signal_over_time():
    spec = Spec.build("s.a >= 0 U[1,2] s.b >= 0", signals={"s": ("a", "b")}, period=1.0)
    a = np.array([1.0, 2.0, -3.0, 4.0, 5.0])
    b = np.array([-1.0, -2.0, 0.5, -1.0, 3.0])
    trace = {"s": np.column_stack([a, b])}
    sig = spec.robustness_signal(trace)
    # t=0: j=1: min(b1=-2, a0=1) = -2; j=2: min(b2=0.5, a0, a1) = 0.5 -> 0.5
    # t=1: j=1: min(b2=0.5, a1=2) = 0.5; j=2: min(b3=-1, ...) -> 0.5
    # t=2: j=1: min(b3=-1, a2=-3) = -3; j=2: min(b4=3, a2=-3, a3) = -3 -> -3
    assert sig.tolist() == [0.5, 0.5, -3.0]


def test_batched_equals_one_by_one():
    spec = Spec.build("G[0,3] F[0,2] (p in A) | dist(p, q) <= 0.5", signals={"p": ("x", "y"), "q": ("x", "y")},
                      sets={"A": Box([0, 0], [1, 1])}, period=1.0)
    rng = np.random.default_rng(1)
    P, Q = rng.normal(size=(7, 6, 2)), rng.normal(size=(7, 6, 2))
    batch = spec.robustness({"p": P, "q": Q})
    assert batch.shape == (7,)
    for i in range(7):
        assert batch[i] == spec.robustness({"p": P[i], "q": Q[i]})


@pytest.mark.parametrize("trace, words", [
    ({"p": np.zeros((3, 2))}, "needs 6"),
    ({"p": np.full((6, 2), np.nan)}, "NaN"),
    ({"p": np.zeros((6, 3))}, "shape"),
    ({"q": np.zeros((6, 2))}, "no signal 'p'"),
])
def test_bad_traces_are_rejected(trace, words):
    spec = Spec.build("G[0,5] p in A", signals={"p": ("x", "y")}, sets={"A": Box([0, 0], [1, 1])})
    with pytest.raises(ValueError, match=words):
        spec.robustness(trace)


def test_csv_round_trip_and_errors(tmp_path):
    t = np.arange(5) * 0.05
    p = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.ones(5)])
    write_csv(tmp_path / "a.csv", t, {"d1": p}, {"d1": ("x", "y", "z")})
    tr = read_csv(tmp_path / "a.csv")
    assert tr.period == pytest.approx(0.05) and tr.components == {"d1": ("x", "y", "z")}
    np.testing.assert_allclose(tr.signals["d1"], p)
    (tmp_path / "b.csv").write_text("t,d1.x\n0,1\n0.1,oops\n")
    with pytest.raises(TraceError, match="line 3, column 2"):
        read_csv(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("time,d1.x\n0,1\n")
    with pytest.raises(TraceError, match="no 't' column"):
        read_csv(tmp_path / "c.csv")
    (tmp_path / "d.csv").write_text("t,d1.x\n0,1\n0.1,1\n0.5,1\n")
    with pytest.raises(TraceError, match="uniformly"):
        read_csv(tmp_path / "d.csv")
    (tmp_path / "e.csv").write_text("t,d1.x,d1.x\n0,1,2\n")  # which one is d1.x?
    with pytest.raises(TraceError, match="duplicate column"):
        read_csv(tmp_path / "e.csv")
    (tmp_path / "f.csv").write_text("t,d1.x\n0," + "1" * 200_000 + "\n")  # beyond csv's field limit
    with pytest.raises(TraceError, match="not a CSV file"):
        read_csv(tmp_path / "f.csv")
    (tmp_path / "g.csv").write_bytes(b"t,d1.x\n0,\xff\n")
    with pytest.raises(TraceError, match="not a text file"):
        read_csv(tmp_path / "g.csv")
