"""Exceptions that map to the toolkit's exit codes: 2 bad input/usage, 1 a check failed."""


class BadInput(ValueError):
    """Bad user input (file, flag, profile, checkpoint): exit code 2, one-line message."""
    exit_code = 2


class CheckFailed(RuntimeError):
    """A validation, tolerance or budget check failed: exit code 1."""
    exit_code = 1
