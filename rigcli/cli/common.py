"""What every rigcli command shares: user errors as one line on stderr, warnings through logging."""

from __future__ import annotations

import logging
import sys

import click

from rigcli.errors import RigcliError
from rigcli.threads import hide_library_warnings

# Exit codes: 0 success, 1 a user error (bad input, unwritable output), 2 usage or a missing feature.
EXIT_USER_ERROR = 1
EXIT_UNAVAILABLE = 2


class CommandHandler(logging.Handler):
    """Log records to stderr as it is when each is written, so that they print above `rig`'s stage display."""

    def emit(self, record: logging.LogRecord) -> None:
        click.echo(self.format(record), err=True)


class CommandFormatter(logging.Formatter):
    """`rig: message` for progress, `rig: warning: message` for anything worse."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self.name = name

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno <= logging.INFO else f"{record.levelname.lower()}: "
        return f"{self.name}: {level}{record.getMessage()}"


def run(command: click.Command, args: list[str] | None = None) -> None:
    """Run `command` as a program: never a traceback for the user's mistakes."""
    name = command.name or "rigcli"
    handler = CommandHandler()
    handler.setFormatter(CommandFormatter(name))
    logger = logging.getLogger("rigcli")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    hide_library_warnings()
    try:
        code = command.main(args=args, prog_name=name, standalone_mode=False)
    except click.ClickException as error:
        error.show()
        code = error.exit_code
    except click.Abort:
        click.echo(f"{name}: interrupted", err=True)
        code = 130
    except RigcliError as error:
        click.echo(f"{name}: error: {' '.join(str(error).splitlines())}", err=True)
        code = EXIT_USER_ERROR
    except KeyboardInterrupt:
        click.echo(f"{name}: interrupted", err=True)
        code = 130
    finally:
        logger.removeHandler(handler)
    sys.exit(code or 0)
