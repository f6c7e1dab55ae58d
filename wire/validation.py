"""One way to say what a pydantic validation error is about (``key.path: message``), and
one way to load a versioned JSON file into its pydantic model."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def describe(exc: ValidationError) -> str:
    """The first error as ``a.b.0: message`` (``(top level)`` when it has no location)."""
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    return f"{where}: {first['msg']}"


def read_json_model(path: str | Path, model: type[M], error: type[ValueError], what: str) -> M:
    """Load a JSON file into ``model``; ``error`` names the file and, for a bad file, what is
    wrong (``what``: e.g. "contract table", for the messages)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: not a JSON {what} ({exc})") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(f"{path}: {describe(exc)}") from None
