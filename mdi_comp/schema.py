"""The ``MdiShadowAPI`` USD schema: per-light settings of the soft-shadow node.

A codeless single-apply API schema (``usd_schemas/mdiShadow``: ``schema.usda`` is the source,
``generatedSchema.usda`` and ``plugInfo.json`` are written by hand in usdGenSchema's form).
Importing this module registers the plugin with USD, which must happen before the first stage is
opened or created in the process (USD builds its schema registry once). :mod:`mdi_comp.stage`
imports it.

Other USD installs (DCCs, ``usdview``) learn the schema from the folder :func:`schema_path`
returns: ``PXR_PLUGINPATH_NAME=$(mdi-comp schema-path)``.
"""

from __future__ import annotations

import os

from .errors import MdiCompError

SCHEMA_NAME = "MdiShadowAPI"
PLUGIN_NAME = "mdiShadow"
NAMESPACE = "mdi"
FILTERS = ("disk", "box", "corners", "line", "image")
#: Attribute name (without ``mdi:``) -> (Sdf value type name, fallback or None for no fallback).
ATTRIBUTES = {
    "enable": ("bool", True),
    "resolution": ("int", 1024),
    "buckets": ("int", 32),
    "samples": ("int", 36),
    "biasMin": ("float", None),
    "biasMax": ("float", None),
    "filter": ("token", None),
    "filterImage": ("asset", None),
}

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
_CANDIDATES = (
    os.path.join(_PACKAGE_DIR, "usd_schemas", PLUGIN_NAME),  # installed wheel
    os.path.join(os.path.dirname(_PACKAGE_DIR), "usd_schemas", PLUGIN_NAME),  # source checkout
)


def _is_plugin_dir(path: str) -> bool:
    return all(os.path.isfile(os.path.join(path, name))
               for name in ("plugInfo.json", "generatedSchema.usda"))


def schema_path() -> str:
    """The folder holding the schema's ``plugInfo.json``.

    Returns
    -------
    str
        ``mdi_comp/usd_schemas/mdiShadow`` inside the installed package, else the top-level
        ``usd_schemas/mdiShadow`` of a source checkout.

    Raises
    ------
    MdiCompError
        Neither folder holds ``plugInfo.json`` and ``generatedSchema.usda``.
    """
    for path in _CANDIDATES:
        if _is_plugin_dir(path):
            return path
    raise MdiCompError(f"the {SCHEMA_NAME} plugin is missing: looked in {', '.join(_CANDIDATES)}")


def register() -> bool:
    """Register the schema plugin with USD (once; later calls do nothing).

    A plugin of the same name that is already known, e.g. found through
    ``PXR_PLUGINPATH_NAME``, is kept.

    Returns
    -------
    bool
        True when a plugin named ``mdiShadow`` is registered afterwards. The schema itself is
        usable only if this ran before the process created its first stage.
    """
    from pxr import Plug

    registry = Plug.Registry()
    if registry.GetPluginWithName(PLUGIN_NAME) is None:
        registry.RegisterPlugins(schema_path())
    return registry.GetPluginWithName(PLUGIN_NAME) is not None


def is_known() -> bool:
    """True when USD's schema registry knows ``MdiShadowAPI`` (so ``ApplyAPI`` works)."""
    from pxr import Usd

    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(SCHEMA_NAME) is not None


def apply(prim) -> bool:
    """Apply ``MdiShadowAPI`` to ``prim`` (a ``Usd.Prim``); True on success.

    Raises
    ------
    MdiCompError
        The schema is unknown to this process (registered after the first stage was created).
    """
    if not is_known():
        raise MdiCompError(f"{prim.GetPath()}: USD does not know {SCHEMA_NAME} in this process "
                           "(import mdi_comp.schema before creating any stage)")
    return bool(prim.ApplyAPI(SCHEMA_NAME))


register()

__all__ = ["SCHEMA_NAME", "PLUGIN_NAME", "ATTRIBUTES", "FILTERS", "schema_path", "register",
           "is_known", "apply"]
