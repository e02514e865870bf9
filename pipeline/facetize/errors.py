"""The exceptions of facetize: one hierarchy, each message naming input and problem."""

from __future__ import annotations


class FacetizeError(Exception):
    """Base class of every error facetize raises on purpose.

    The message reads ``<input>: <what is wrong>``; the CLI prints it as
    ``facetize: error: <message>`` and exits with status 2.
    """


class InputError(FacetizeError, ValueError):
    """The input (a file, a shape, an option value) cannot be used as given."""


class ResourceError(FacetizeError):
    """The job would need more memory or more planes than it is allowed."""


class OutputError(FacetizeError, OSError):
    """The output cannot be written where it was asked to go."""


class InternalError(FacetizeError, RuntimeError):
    """A stage of the core failed its own consistency check (a bug: please report it)."""


class FacetizeWarning(UserWarning):
    """A result was made, but not as well as asked (the message says what and why)."""


def named(source: object, error: FacetizeError) -> FacetizeError:
    """Return `error` of the same class with its message prefixed by ``source:``.

    Parameters
    ----------
    source : object
        What the user handed in (a path, a shape); its ``str`` names it.
    error : FacetizeError
        An error raised by a stage, whose message does not yet name the input.
    """
    prefix = f"{source}: "
    message = str(error)
    if message.startswith(prefix):
        return error
    return type(error)(prefix + message)
