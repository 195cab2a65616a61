"""vimagen: VIMA-Bench-style tabletop data (our own PyBullet re-implementation) for vision-language policies."""
from vimagen.quiet import silenced

# 0.4: PNGs without row filters (the same pixels, other bytes; issue 17); 0.3: VIMA's oracle by default, VIMA's
# placement spread (issue 16); 0.2: VIMA-Bench look (issue 10).
__version__ = "0.4.0"
# Data of another minor version differs and is never merged or resumed with it.
GENERATOR_VERSION = f"vimagen-{__version__}"

with silenced(2):
    import pybullet  # noqa: F401  (its C module prints a build banner to stderr when first imported)
