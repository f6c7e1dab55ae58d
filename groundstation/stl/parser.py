"""The STL text syntax: a small recursive-descent parser with positioned errors.

Grammar (loosest binding first; ``->`` is right-associative, ``U`` left-associative)::

    formula  := 'forall' IDENT (',' IDENT)? ':' formula | implies
    implies  := or ('->' implies)?
    or       := and ('|' and)*
    and      := until ('&' until)*
    until    := unary ('U' interval unary)*
    unary    := '!' unary | 'G' interval unary | 'F' interval unary | primary
    primary  := '(' formula ')' | 'true' | 'false' | atom
    atom     := IDENT 'in' IDENT                       # x in Goal
              | IDENT '.' IDENT CMP NUMBER             # x.z >= 0.5
              | 'dist' '(' IDENT ',' IDENT ')' CMP NUMBER
    interval := '[' NUMBER ',' NUMBER ']'              # seconds, 0 <= a <= b
    CMP      := '>=' | '<=' | '>' | '<'

``#`` starts a comment that runs to the end of the line.

Limits: formulas nest at most :data:`MAX_DEPTH` deep (parentheses, ``!``, ``G``, ``F``,
``->``, ``forall``) and are at most :data:`MAX_TEXT_CHARS` long; numbers must be finite.
Parsing takes time linear in the text.
"""

from __future__ import annotations

import bisect
import math
import re
from dataclasses import dataclass

from groundstation.stl.syntax import (
    FALSE,
    TRUE,
    Always,
    And,
    Compare,
    Constant,
    Distance,
    Eventually,
    Forall,
    Formula,
    Implies,
    InSet,
    Not,
    Or,
    Position,
    Until,
)

KEYWORDS = {"G", "F", "U", "forall", "in", "dist", "true", "false"}
MAX_DEPTH = 50  # nested operators; deeper formulas are refused (raise it here if ever needed)
MAX_TEXT_CHARS = 1_000_000  # characters of formula text


class STLSyntaxError(ValueError):
    """A formula text that does not parse; ``line`` and ``column`` are 1-based."""

    def __init__(self, message: str, text: str, line: int, column: int):
        self.message, self.line, self.column = message, line, column
        lines = text.split("\n")
        source_line = lines[line - 1] if 0 < line <= len(lines) else ""
        if len(source_line) > 120:  # a window around the column, not a line of megabytes
            start = max(0, column - 60)
            source_line, column = source_line[start:start + 120], column - start
        caret = " " * (column - 1) + "^"
        super().__init__(f"line {line}, column {self.column}: {message}\n  {source_line}\n  {caret}")


@dataclass(frozen=True)
class _Token:
    kind: str  # 'ident', 'number', 'op', 'end'
    text: str
    offset: int


_TOKEN_RE = re.compile(
    r"""
    (?P<space>\s+|\#[^\n]*)
  | (?P<number>[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?)
  | (?P<ident>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>->|>=|<=|[!&|()\[\],:.<>])
  | (?P<bad>.)
    """,
    re.VERBOSE | re.DOTALL,
)


def _tokenize(text: str) -> list[_Token]:
    tokens = []
    for m in _TOKEN_RE.finditer(text):
        kind = m.lastgroup
        if kind == "bad":
            raise _error(text, m.start(), f"unexpected character {m.group()!r}")
        if kind != "space":
            tokens.append(_Token(kind, m.group(), m.start()))
    tokens.append(_Token("end", "", len(text)))
    return tokens


def _line_col(text: str, offset: int, line_starts: list[int] | None = None) -> tuple[int, int]:
    """1-based (line, column) of ``offset``; ``line_starts`` (offsets of every line's start)
    makes it O(log n)."""
    if line_starts is None:
        line_starts = _line_starts(text)
    line = bisect.bisect_right(line_starts, offset)
    return line, offset - line_starts[line - 1] + 1


def _line_starts(text: str) -> list[int]:
    return [0] + [m.end() for m in re.finditer("\n", text)]


def _error(text: str, offset: int, message: str) -> STLSyntaxError:
    return STLSyntaxError(message, text, *_line_col(text, offset))


def _describe(tok: _Token) -> str:
    return "end of input" if tok.kind == "end" else repr(tok.text)


class _Parser:
    def __init__(self, text: str):
        if len(text) > MAX_TEXT_CHARS:
            raise STLSyntaxError(f"the formula is {len(text)} characters long, more than "
                                 f"groundstation.stl.parser.MAX_TEXT_CHARS = {MAX_TEXT_CHARS}", "", 1, 1)
        self.text = text
        self.tokens = _tokenize(text)
        self.line_starts = _line_starts(text)
        self.i = 0
        self.depth = 0

    def nested(self, parse_inner, tok: _Token):
        """parse_inner() one level deeper; refused past MAX_DEPTH."""
        if self.depth >= MAX_DEPTH:
            raise self.fail(f"the formula nests deeper than {MAX_DEPTH} operators "
                            "(groundstation.stl.parser.MAX_DEPTH)", tok)
        self.depth += 1
        try:
            return parse_inner()
        finally:
            self.depth -= 1

    # helpers ---------------------------------------------------------------------------
    @property
    def tok(self) -> _Token:
        return self.tokens[self.i]

    def pos(self, tok: _Token | None = None) -> Position:
        return _line_col(self.text, (tok or self.tok).offset, self.line_starts)

    def at(self, text: str) -> bool:
        return self.tok.text == text and self.tok.kind in ("op", "ident")

    def expect(self, text: str, what: str | None = None) -> _Token:
        if not self.at(text):
            raise self.fail(f"expected {what or repr(text)}, found {_describe(self.tok)}")
        tok = self.tok
        self.i += 1
        return tok

    def fail(self, message: str, tok: _Token | None = None) -> STLSyntaxError:
        return STLSyntaxError(message, self.text, *self.pos(tok))

    def ident(self, what: str) -> str:
        tok = self.tok
        if tok.kind != "ident" or tok.text in KEYWORDS:
            raise self.fail(f"expected {what}, found {_describe(tok)}")
        self.i += 1
        return tok.text

    def number(self, what: str) -> float:
        tok = self.tok
        if tok.kind != "number":
            raise self.fail(f"expected {what} (a number), found {_describe(tok)}")
        value = float(tok.text)
        if not math.isfinite(value):
            raise self.fail(f"{what}: {tok.text} is too large for a number")
        self.i += 1
        return value

    # grammar ---------------------------------------------------------------------------
    def parse(self) -> Formula:
        f = self.formula()
        if self.tok.kind != "end":
            raise self.fail(f"expected an operator or end of input, found {_describe(self.tok)}")
        return f

    def formula(self) -> Formula:
        if self.at("forall"):
            start = self.tok
            self.i += 1
            names = [self.ident("a variable name after 'forall'")]
            if self.at(","):
                self.i += 1
                names.append(self.ident("a second variable name"))
                if names[0] == names[1]:
                    raise self.fail("the two variables of 'forall' must differ", start)
            self.expect(":", "':' after the forall variables")
            return Forall(tuple(names), self.nested(self.formula, start), pos=self.pos(start))
        return self.implies()

    def implies(self) -> Formula:
        start = self.tok
        left = self.disjunction()
        if self.at("->"):
            self.i += 1
            return Implies(left, self.nested(self.implies, start), pos=self.pos(start))
        return left

    def disjunction(self) -> Formula:
        return self.junction("|", self.conjunction, Or)

    def conjunction(self) -> Formula:
        return self.junction("&", self.until, And)

    def junction(self, op: str, operand, node) -> Formula:
        start = self.tok
        args = [operand()]
        while self.at(op):
            self.i += 1
            args.append(operand())
        return args[0] if len(args) == 1 else node(tuple(args), pos=self.pos(start))

    def until(self) -> Formula:
        start = self.tok
        left = self.unary()
        chained = 0  # each U nests the formula so far one level deeper
        while self.at("U"):
            if self.depth + chained >= MAX_DEPTH:
                raise self.fail(f"the formula nests deeper than {MAX_DEPTH} operators "
                                "(groundstation.stl.parser.MAX_DEPTH)")
            chained += 1
            self.i += 1
            lo, hi = self.interval("U")
            left = Until(lo, hi, left, self.unary(), pos=self.pos(start))
        return left

    def unary(self) -> Formula:
        start = self.tok
        if self.at("!"):
            self.i += 1
            return Not(self.nested(self.unary, start), pos=self.pos(start))
        if self.at("G") or self.at("F"):
            op = self.tok.text
            self.i += 1
            lo, hi = self.interval(op)
            node = Always if op == "G" else Eventually
            return node(lo, hi, self.nested(self.unary, start), pos=self.pos(start))
        return self.primary()

    def interval(self, op: str) -> tuple[float, float]:
        if not self.at("["):
            raise self.fail(
                f"expected '[' after {op}: temporal operators need a bounded interval [a,b] "
                f"in seconds, found {_describe(self.tok)}"
            )
        open_tok = self.tok
        self.i += 1
        lo = self.number("the interval start")
        self.expect(",", "',' between the interval bounds")
        hi = self.number("the interval end")
        self.expect("]", "']' closing the interval")
        if lo < 0:
            raise self.fail(f"interval [{lo:g},{hi:g}] starts before 0", open_tok)
        if hi < lo:
            raise self.fail(f"interval [{lo:g},{hi:g}] is reversed (end before start)", open_tok)
        return lo, hi

    def primary(self) -> Formula:
        tok = self.tok
        if self.at("("):
            self.i += 1
            f = self.nested(self.formula, tok)
            self.expect(")", "')'")
            return f
        if self.at("true") or self.at("false"):
            self.i += 1
            return Constant(tok.text == "true", pos=self.pos(tok))
        if self.at("dist"):
            self.i += 1
            self.expect("(", "'(' after dist")
            a = self.ident("a signal name")
            self.expect(",", "',' between the two signals of dist")
            b = self.ident("a signal name")
            self.expect(")", "')' closing dist(...)")
            op = self.comparison()
            return Distance(a, b, op, self.number("a distance"), pos=self.pos(tok))
        if tok.kind == "ident" and tok.text not in KEYWORDS:
            signal = self.ident("a signal name")
            if self.at("in"):
                self.i += 1
                return InSet(signal, self.ident("a set name after 'in'"), pos=self.pos(tok))
            if self.at("."):
                self.i += 1
                component = self.ident("a component name after '.'")
                op = self.comparison()
                return Compare(signal, component, op, self.number("a value"), pos=self.pos(tok))
            raise self.fail(
                f"expected 'in SET' or '.component OP value' after signal {signal!r}, "
                f"found {_describe(self.tok)}"
            )
        raise self.fail(f"expected a formula, found {_describe(tok)}")

    def comparison(self) -> str:
        for op in (">=", "<=", ">", "<"):
            if self.at(op):
                self.i += 1
                return op
        raise self.fail(f"expected a comparison (>=, <=, >, <), found {_describe(self.tok)}")


def parse(text: str) -> Formula:
    """Parse STL text into a formula; raises :class:`STLSyntaxError` naming line and column."""
    return _Parser(text).parse()


__all__ = ["parse", "STLSyntaxError", "TRUE", "FALSE"]
