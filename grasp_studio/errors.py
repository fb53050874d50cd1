"""The one exception family the CLI and the studio turn into a one-line message.

Every stage raises a subclass of :class:`GraspStudioError` (also a ``ValueError``) for bad
input: a file that cannot be read, an array of the wrong shape, a corrupt checkpoint. The
command line prints ``error: <message>`` and exits with status 2; the studio shows the message
as a notification and stays up. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class GraspStudioError(ValueError):
    """Bad input, explained in one line."""
