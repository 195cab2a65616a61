"""vimagen: VIMA-Bench-style tabletop data (our own PyBullet re-implementation) for vision-language policies."""
from vimagen.quiet import silenced

__version__ = "0.1.0"
GENERATOR_VERSION = f"vimagen-{__version__}"

with silenced(2):
    import pybullet  # noqa: F401  (its C module prints a build banner to stderr when first imported)
