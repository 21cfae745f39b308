"""mdi-comp: soft-shadow AOVs by depth-dependent filtering of multi-layer depth images.

Keating & Max, "Shadow Penumbras for Complex Objects by Depth-Dependent Filtering of Multi-Layer
Depth Images" (1999), from USD stages to EXR AOVs.

Importing the package does no work: ``mdi_comp.render`` loads the pipeline on first use.
"""

__version__ = "0.1.0"
__all__ = ["render"]


def __getattr__(name):
    if name == "render":
        from .api import render

        return render
    raise AttributeError(f"module 'mdi_comp' has no attribute {name!r}")
