"""Errors a user can fix: the CLI prints them as one line and exits non-zero, no traceback."""


class UserError(Exception):
    """Bad configuration or input; the message names the problem and what to do."""


class MissingWeights(UserError, FileNotFoundError):
    pass
