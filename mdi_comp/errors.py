"""The one exception type the CLI turns into a single error line and a non-zero exit."""


class MdiCompError(Exception):
    """A problem with the user's input: stage, prim, file or flag, named in the message."""

    exit_code = 1


class UsageError(MdiCompError):
    """A bad flag or flag value (exit status 2)."""

    exit_code = 2
