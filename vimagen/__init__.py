"""vimagen: VIMA-Bench-style tabletop data (our own PyBullet re-implementation) for vision-language policies."""
from vimagen.quiet import silenced

__version__ = "0.2.0"  # 0.2: VIMA-Bench look (issue 10); data of 0.1 differs and is never merged or resumed with it
GENERATOR_VERSION = f"vimagen-{__version__}"

with silenced(2):
    import pybullet  # noqa: F401  (its C module prints a build banner to stderr when first imported)
