"""Errors that reach the operator as one line and a non-zero exit status.

Anything a user can get wrong (a file, a column, a parameter, a port) raises
:class:`UserError` with a message that names the problem: the file, line and
column, or the parameter and its unit. The CLI prints it as one line on stderr
and exits with status 2 -- never a traceback.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_UNSTABLE = 3  #: a configuration or control law outside the proven stable region
EXIT_INTERRUPTED = 130


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""

    exit_status = EXIT_USAGE


class ConfigError(UserError, ValueError):
    """A configuration value is out of range; the message names field and unit."""


class StabilityError(ConfigError):
    """The stability proof refused a configuration or control law: one line naming the case, exit status 3."""

    exit_status = EXIT_UNSTABLE
