import os
import tempfile

import pytest

# Generated shapes and textures go to a per-run cache, so tests never depend on a developer's ~/.cache.
os.environ.setdefault("VIMAGEN_CACHE", tempfile.mkdtemp(prefix="vimagen-cache-"))


@pytest.fixture(scope="session")
def world():
    from vimagen.sim.world import World

    w = World()
    yield w
    w.close()


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """A tiny dataset made by the CLI: 2 episodes of each of the four core tasks."""
    from typer.testing import CliRunner

    from vimagen.cli import app

    out = tmp_path_factory.mktemp("data") / "vima"
    tasks = "visual_manipulation,rotate,follow_order,sweep_without_exceeding"
    result = CliRunner().invoke(app, ["generate", "--tasks", tasks, "--n", "8", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out
