"""``mdi-comp schema-path``: where the MdiShadowAPI USD plugin lives."""

from __future__ import annotations

import click


@click.command("schema-path")
def schema_path():
    """Print the folder of the MdiShadowAPI schema plugin.

    \b
    Make other USD tools know the schema with
      export PXR_PLUGINPATH_NAME=$(mdi-comp schema-path)
    """
    from ..schema import schema_path as find  # pxr is imported only when the command runs

    click.echo(find())
