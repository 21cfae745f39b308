"""``mdi-comp``: the command group. ``mdi-comp STAGE`` is short for ``mdi-comp render STAGE``."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

import click

from ..errors import MdiCompError
from . import render_cmd, schema_cmd, shadow_cmd


class _DefaultGroup(click.Group):
    """A group whose unknown first word is the ``render`` command's STAGE."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h",
                                                                      "--version"):
            args = ["render", *args]
        elif not args:
            args = ["--help"]
        return super().parse_args(ctx, args)


@click.group(cls=_DefaultGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mdi-comp")
def cli():
    """Soft-shadow AOVs from USD stages by filtering multi-layer depth images
    (Keating & Max 1999).

    \b
      mdi-comp STAGE [options]          render the stage's shadow AOVs
      mdi-comp --example poles_and_bush the bundled example
      mdi-comp shadow --mdi L.exr --deep CAM.exr --output OUT.exr
                                        the AOVs from deep files alone
      mdi-comp schema-path              the MdiShadowAPI plugin folder
    """


cli.add_command(render_cmd.render)
cli.add_command(schema_cmd.schema_path)
cli.add_command(shadow_cmd.shadow)


class Terminated(BaseException):
    """SIGTERM or SIGHUP (a farm's kill, a timeout, a closed terminal): unwinds like an
    interrupt, so that every output being written is unlinked, none half-written or renamed into
    place."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _terminate_unwinds():
    """SIGTERM and SIGHUP raise :class:`Terminated` in the main thread for the block (where a
    signal can be handled: not when main() runs in another thread); one ignored (``nohup``)
    stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(signum)

    previous = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def main(argv=None) -> int:
    """Console entry point: one error line and a non-zero status for bad input; 128 + the
    signal after an interrupt, SIGTERM or SIGHUP, the outputs being written unlinked."""
    try:
        with _terminate_unwinds():
            rv = cli.main(args=argv, prog_name="mdi-comp", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:  # usage errors: one line, like every other error
        click.echo(f"mdi-comp: error: {exc.format_message()}", err=True)
        return 2
    except click.exceptions.Abort:
        click.echo("mdi-comp: interrupted", err=True)
        return 128 + signal.SIGINT
    except Terminated as exc:
        click.echo(f"mdi-comp: terminated ({signal.Signals(exc.signum).name})", err=True)
        return 128 + exc.signum
    except MdiCompError as exc:
        click.echo(f"mdi-comp: error: {exc}", err=True)
        return exc.exit_code
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
