"""The one error type for bad user input: the command line prints its message on one line and exits 2."""


class UserError(ValueError):
    """Bad input from a user (a file, a flag, a setting). The message names the problem."""
