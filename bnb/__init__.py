"""bnb: a small branch-and-bound for disjunctive QPs: dual active-set and warm-started ProxQP relaxations.

    minimise ½ xᵀPx + qᵀx + const  s.t.  lb ≤ x ≤ ub,  l ≤ A x ≤ u on rows in no group,
    and for every group at least one of its rows holds.

```python
prob = bnb.DisjunctiveQP(P, q, A, l, u, groups, lb, ub)
sol = bnb.solve(prob)  # sol.x, sol.objective, sol.status, sol.sides, sol.stats
```
"""

from importlib import metadata as _metadata

from ._errors import BnBError as BnBError
from ._errors import InputError as InputError
from ._group_view import GroupView as GroupView
from .bigm import BigM as BigM
from .bigm import to_big_m as to_big_m
from .dive import Links as Links
from .presolve import PresolveReport as PresolveReport
from .problem import DisjunctiveQP as DisjunctiveQP
from .problem import Groups as Groups
from .recording import load_options as load_options
from .recording import record as record
from .search import solve as solve
from .solution import Solution as Solution
from .solution import Stats as Stats
from .solution import Status as Status

try:
    __version__ = _metadata.version("jvo")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "BigM",
    "BnBError",
    "DisjunctiveQP",
    "GroupView",
    "Groups",
    "InputError",
    "Links",
    "PresolveReport",
    "Solution",
    "Stats",
    "Status",
    "load_options",
    "record",
    "solve",
    "to_big_m",
    "__version__",
]
