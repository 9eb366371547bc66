"""The project's one exception type."""


class LctFfError(ValueError):
    """Bad input or configuration anywhere in lct_ff.

    A subclass of :class:`ValueError`, so callers that expect the standard exception for a bad
    value keep working. Messages name the offending value and what was expected.
    """
