"""Errors a user can cause: the CLI prints them as one line and exits with code 2."""


class UserInputError(ValueError):
    """A bad input named by the user: a config, a file, a name or an impossible request.

    The message is one sentence that names the input and says what was expected.
    """
