"""`python -m vimagen`: the same command line as `vimagen`."""
from vimagen.cli import app

app(prog_name="vimagen")
