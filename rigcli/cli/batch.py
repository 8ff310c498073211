"""`rig-batch FOLDER`: rig whole folders in parallel (not yet available)."""

from __future__ import annotations

import click

from rigcli.cli.common import EXIT_UNAVAILABLE, run


@click.command(name="rig-batch", context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args: tuple[str, ...]) -> int:
    """Rig every mesh in a folder. Not yet available: rig files one at a time with `rig`."""
    click.echo("rig-batch: not yet available; rig files one at a time with `rig`", err=True)
    return EXIT_UNAVAILABLE


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
