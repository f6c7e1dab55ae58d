"""One way to say what a pydantic validation error is about: ``key.path: message``."""

from __future__ import annotations

from pydantic import ValidationError


def describe(exc: ValidationError) -> str:
    """The first error as ``a.b.0: message`` (``(top level)`` when it has no location)."""
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    return f"{where}: {first['msg']}"
