"""The package's exception classes."""


class InputError(Exception):
    """Base of the errors about invalid input, raised on purpose with a message for the user.

    `BnBError` derives from it, and so does `jvo.JvoError` (jvo builds on bnb; bnb imports
    nothing of jvo), so a front end such as the ``jvo`` command line reports every input error of
    both packages with one ``except bnb.InputError``.
    """


class BnBError(InputError, ValueError):
    """Invalid input to `bnb`: a malformed `DisjunctiveQP`, `warm_sides` or solver option, or a
    problem file that cannot be read.

    Infeasible or unbounded problems are *not* errors: `bnb.solve` reports them in
    `Solution.status`.
    """
