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
"""

from __future__ import annotations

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


class STLSyntaxError(ValueError):
    """A formula text that does not parse; ``line`` and ``column`` are 1-based."""

    def __init__(self, message: str, text: str, line: int, column: int):
        self.message, self.line, self.column = message, line, column
        source_line = text.splitlines()[line - 1] if text.splitlines() else ""
        caret = " " * (column - 1) + "^"
        super().__init__(f"line {line}, column {column}: {message}\n  {source_line}\n  {caret}")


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
    """,
    re.VERBOSE,
)


def _tokenize(text: str) -> list[_Token]:
    tokens, offset = [], 0
    while offset < len(text):
        m = _TOKEN_RE.match(text, offset)
        if m is None:
            raise _error(text, offset, f"unexpected character {text[offset]!r}")
        if m.lastgroup != "space":
            tokens.append(_Token(m.lastgroup, m.group(), offset))
        offset = m.end()
    tokens.append(_Token("end", "", len(text)))
    return tokens


def _line_col(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset) + 1
    column = offset - (text.rfind("\n", 0, offset) + 1) + 1
    return line, column


def _error(text: str, offset: int, message: str) -> STLSyntaxError:
    return STLSyntaxError(message, text, *_line_col(text, offset))


def _describe(tok: _Token) -> str:
    return "end of input" if tok.kind == "end" else repr(tok.text)


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0

    # helpers ---------------------------------------------------------------------------
    @property
    def tok(self) -> _Token:
        return self.tokens[self.i]

    def pos(self, tok: _Token | None = None) -> Position:
        return _line_col(self.text, (tok or self.tok).offset)

    def at(self, text: str) -> bool:
        return self.tok.text == text and self.tok.kind in ("op", "ident")

    def expect(self, text: str, what: str | None = None) -> _Token:
        if not self.at(text):
            raise self.fail(f"expected {what or repr(text)}, found {_describe(self.tok)}")
        tok = self.tok
        self.i += 1
        return tok

    def fail(self, message: str, tok: _Token | None = None) -> STLSyntaxError:
        return _error(self.text, (tok or self.tok).offset, message)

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
        self.i += 1
        return float(tok.text)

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
            return Forall(tuple(names), self.formula(), pos=self.pos(start))
        return self.implies()

    def implies(self) -> Formula:
        start = self.tok
        left = self.disjunction()
        if self.at("->"):
            self.i += 1
            return Implies(left, self.implies(), pos=self.pos(start))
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
        while self.at("U"):
            self.i += 1
            lo, hi = self.interval("U")
            left = Until(lo, hi, left, self.unary(), pos=self.pos(start))
        return left

    def unary(self) -> Formula:
        start = self.tok
        if self.at("!"):
            self.i += 1
            return Not(self.unary(), pos=self.pos(start))
        if self.at("G") or self.at("F"):
            op = self.tok.text
            self.i += 1
            lo, hi = self.interval(op)
            node = Always if op == "G" else Eventually
            return node(lo, hi, self.unary(), pos=self.pos(start))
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
            f = self.formula()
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
