"""Property-based fuzzing of what users and peers feed the tools: mission documents and
YAML text, STL text, trace CSVs. Each input either loads or is refused with the input's own
error type; nothing else escapes. (Wire payloads: tests/wire/test_messages.py.) Profiles:
tests/conftest.py."""

import copy

import yaml
from hypothesis import given
from hypothesis import strategies as st

from groundstation.examples import MISSIONS_DIR
from groundstation.mission import MissionError, mission_from_dict
from groundstation.stl import STLSyntaxError, Spec, SpecError, parse
from groundstation.stl.sets import Box
from groundstation.stl.trace import TraceError, read_csv
from wire.validation import YAMLInputError, load_yaml

MISSION_TEXT = (MISSIONS_DIR / "reach-avoid-2.yaml").read_text()
MISSION = yaml.safe_load(MISSION_TEXT)

values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


@given(st.data())
def test_a_mutated_mission_loads_or_is_named(data):
    doc = copy.deepcopy(MISSION)
    for _ in range(data.draw(st.integers(1, 3))):
        node = doc  # walk down to a random key, and replace what is there
        while True:
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            key = data.draw(st.sampled_from(keys)) if keys else None
            if key is None or not isinstance(node[key], (dict, list)) or not node[key] or data.draw(st.booleans()):
                break
            node = node[key]
        if key is not None:
            node[key] = data.draw(values)
    try:
        mission_from_dict(doc, "fuzz.yaml")
    except MissionError as e:
        assert str(e).startswith("fuzz.yaml")


@given(st.data())
def test_mutated_mission_text_loads_or_is_named(data):
    text = MISSION_TEXT
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        text = text[:i] + data.draw(st.text(max_size=6)) + text[i + data.draw(st.integers(0, 6)):]
    try:
        doc = load_yaml(text, "fuzz.yaml")
    except (YAMLInputError, yaml.YAMLError):
        return
    try:
        mission_from_dict(doc, "fuzz.yaml")
    except MissionError:
        pass


TOKENS = ["G", "F", "U", "[", "]", "(", ")", ",", "!", "&", "|", "->", "forall", "d", ":", "in", "A", "x", ".",
          "z", ">=", "<", "0", "1", "2.5", "1e400", "-1", "dist", "true", "\n", "#c\n", "$"]
SETS = {"A": Box([0, 0, 0], [1, 1, 1])}


@given(st.lists(st.sampled_from(TOKENS), max_size=40) | st.text(max_size=60).map(lambda t: [t]))
def test_stl_text_parses_or_is_positioned(tokens):
    text = " ".join(tokens)
    try:
        Spec.build(parse(text), signals={"x": ("x", "y", "z"), "d": ("x", "y", "z")}, sets=SETS, period=0.5)
    except STLSyntaxError as e:
        assert e.line >= 1 and e.column >= 1
    except SpecError:
        pass


@given(st.text(alphabet=st.sampled_from(list("t,x.yz0123456789.-e\n\"nainf ")), max_size=200))
def test_a_trace_csv_reads_or_is_named(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("csv") / "trace.csv"
    path.write_text(text)
    try:
        read_csv(path)
    except TraceError as e:
        assert str(path) in str(e)
