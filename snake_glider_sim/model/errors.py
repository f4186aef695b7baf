"""Error types raised by the model library at its boundary."""


class ModelInputError(ValueError):
    """A caller passed something the model cannot use (wrong shape, non-finite, out of range).

    The message names the argument and what was wrong with it; it is meant to be shown to a
    user as is (nodes and command-line tools print it without a traceback).
    """
