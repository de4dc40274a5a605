"""The base of every error the project raises for bad input, so the CLI can tell them from bugs.

An :class:`LwmnavError` means the user can fix something (a config value, a dataset file, a
run folder); its message names what and where. The CLI prints it as one line. Anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations


class LwmnavError(Exception):
    """Bad input the user can fix; the message names the file or field and what was expected."""


class EncoderWeightsError(LwmnavError, ValueError):
    """A weights file does not fit the encoder (or metric backbone) it was given to."""


class DataError(LwmnavError, ValueError):
    """A dataset file is missing or malformed; the message names the file and the field."""
