"""The one family of errors a user can cause (bad file, bad argument, unknown name).

The CLI prints any of them as a single line on stderr and exits with status 2; everything else is a
bug and keeps its traceback."""


class UserError(ValueError):
    """Bad input from the user; the message names the input and the problem."""


class DataError(UserError):
    """A data file is malformed, or too short for what was asked of it."""


class CheckpointError(UserError):
    """A run folder is missing, incomplete, corrupt, or does not match the model."""
