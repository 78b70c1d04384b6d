"""The package's exception class."""


class BnBError(ValueError):
    """Invalid input to `bnb`: a malformed `DisjunctiveQP`, `warm_sides` or solver option.

    Infeasible or unbounded problems are *not* errors: `bnb.solve` reports them in
    `Solution.status`.
    """
