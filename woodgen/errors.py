"""User-facing errors.

Every problem caused by input (a bad parameter, an unknown species, a corrupt
preset, an unwritable path) is raised as :class:`WoodgenError`. The CLI prints its
message as one line and exits with status 2; library callers can catch it.
"""


class WoodgenError(ValueError):
    """An input problem, reported to the user as one line."""


class SpecError(WoodgenError):
    """A simulation or export parameter is missing, malformed or out of range."""


class SpecTypeError(SpecError, TypeError):
    """A parameter has the wrong type (a bool or a string where a number belongs, a
    fraction where a whole number belongs). Both ``except TypeError`` and ``except
    SpecError`` catch it; the CLI reports it as one line like any input error."""


class BudgetExceeded(WoodgenError):
    """A simulation Section needed more solver iterations than its budget
    (``woodgen.simulation.options.Numerics.step_budget``): the input drives the
    solver somewhere it cannot settle. ``section`` and ``budget`` (iterations)
    say which; the batch runner can tell it from other input errors by its
    class."""

    def __init__(self, message: str, section: int = 0, budget: int = 0):
        super().__init__(message)
        self.section = section
        self.budget = budget


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (SIGINT, SIGTERM): work already finished is
    kept, unfinished work removed. ``signum`` is the signal; ``detail`` says what
    was stopped and cleaned up."""

    def __init__(self, signum: int = 2, detail: str = ""):
        super().__init__(signum, detail)
        self.signum = signum
        self.detail = detail
