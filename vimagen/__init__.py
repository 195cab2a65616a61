"""vimagen: VIMA-Bench-style tabletop data (our own PyBullet re-implementation) for vision-language policies."""
__version__ = "0.1.0"
GENERATOR_VERSION = f"vimagen-{__version__}"
