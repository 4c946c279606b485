"""The one exception type a user can cause; the CLI turns it into one sentence and exit 2."""


class SafexError(Exception):
    """A problem with the user's input (file, option, environment), stated as one sentence."""
