"""The error for bad input (a missing file, an impossible setting): the CLI prints it as one line, no traceback."""


class UserError(ValueError):
    """Bad input; the message names the file or value and the fix."""
