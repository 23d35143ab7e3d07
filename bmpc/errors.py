"""The one exception type the command line turns into a one-line message and exit code 2."""


class InputError(Exception):
    """Bad input from the user: a file, field or flag that cannot be used. The message names it."""
