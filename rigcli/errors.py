"""Errors that are the user's to fix: the command line prints them as one line, never a traceback."""


class RigcliError(Exception):
    """A problem with the user's input, output path or environment."""


class InputError(RigcliError, ValueError):
    """An input file that cannot be used: unreadable, empty, degenerate or malformed."""


class ModelMissing(RigcliError):
    """A trained model the pipeline needs is not installed."""


class SkeletonError(RigcliError, ValueError):
    """A skeleton that is not a single rooted tree."""
