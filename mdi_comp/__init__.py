"""mdi-comp: soft-shadow AOVs by depth-dependent filtering of multi-layer depth images.

Keating & Max, "Shadow Penumbras for Complex Objects by Depth-Dependent Filtering of Multi-Layer
Depth Images" (1999), from USD stages to EXR AOVs. Importing the package does no work.
"""

__version__ = "0.1.0"
