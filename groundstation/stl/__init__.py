"""Signal Temporal Logic: syntax, parser, sets, exact and smooth robustness.

Typical use::

    from groundstation.stl import Spec, Box
    spec = Spec.build("G[0,20] !(x in Unsafe) & F[0,20] (x in Goal)",
                      signals={"x": ("x", "y")},
                      sets={"Unsafe": Box([-1, -1], [1, 1]), "Goal": Box([2, 2], [2.5, 2.5])},
                      period=1.0)
    rho = spec.robustness({"x": trajectory})      # trajectory: (T, 2) array, metres
"""

from groundstation.stl.parser import STLSyntaxError, parse
from groundstation.stl.sets import Ball, Box, Complement, Polytope, Set, set_from_dict
from groundstation.stl.smooth import smooth_robustness
from groundstation.stl.smooth_value import SmoothValue
from groundstation.stl.spec import Spec, SpecError
from groundstation.stl.syntax import (
    FALSE,
    TRUE,
    Always,
    And,
    Compare,
    Constant,
    Distance,
    Eventually,
    F,
    Forall,
    Formula,
    G,
    Implies,
    InSet,
    Not,
    Or,
    U,
    Until,
    to_text,
)

__all__ = [name for name in dir() if not name.startswith("_")]
