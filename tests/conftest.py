import atexit
import errno
import os
import secrets
import shutil
import tempfile

import pytest

# Generated shapes and textures go to a per-run cache, so tests never depend on a developer's ~/.cache; the run
# removes it when it ends (one left behind per run filled /tmp with them).
if "VIMAGEN_CACHE" not in os.environ:
    os.environ["VIMAGEN_CACHE"] = tempfile.mkdtemp(prefix="vimagen-cache-")
    atexit.register(shutil.rmtree, os.environ["VIMAGEN_CACHE"], ignore_errors=True)

# Ray 2.61 requires token authentication on every cluster, and a process keeps the first token it reads: the local
# Ray that `--backend ray` starts and the Ray head that tests/test_eval_ray.py starts must share one, so the whole
# run has a token of its own, in the environment only (Ray before 2.52 ignores both variables).
if not (os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")):
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    os.environ.setdefault("RAY_AUTH_MODE", "token")


def _default_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def default_sigint():
    """A Popen `preexec_fn` that gives the child SIGINT as a terminal does. A shell without job control starts its
    background commands (`./.ci/run &`, nohup) with SIGINT ignored, and Python then installs no KeyboardInterrupt
    handler: without this a Ctrl-C test would pass or fail with how the test runner was started."""
    return _default_sigint


@pytest.fixture
def disk_full():
    """A stand-in for any write call that fails as a full disk does (ENOSPC): monkeypatch it over the call."""

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    return full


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


# ------------------------------------------------------------------------ the trainer's tests (torch, transformers)
@pytest.fixture(scope="module")
def one_thread():
    """Tiny models run faster on one thread, and the test machines are shared: a trainer test module marks itself
    with `pytestmark = pytest.mark.usefixtures("one_thread")`."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def litevlp_m(small_dataset, tmp_path_factory):
    """small_dataset converted to litevlp-m (history and goal images)."""
    from converters.convert import ConvertOptions, convert_dataset

    out = tmp_path_factory.mktemp("litevlp") / "m"
    convert_dataset(small_dataset, out, ConvertOptions("litevlp-m"), workers=1)
    return out


@pytest.fixture(scope="module")
def tiny(litevlp_m, tmp_path_factory):
    """A random tiny LiteVLP with a tokenizer from litevlp_m. 112-pixel tiles: 16 tokens of 28x28 pixels per image,
    so MOC finds static blocks in real frames."""
    from litevlp_train.tiny import make_tiny

    return make_tiny(tmp_path_factory.mktemp("ckpt") / "tiny", data=litevlp_m, image_size=112)


@pytest.fixture(scope="module")
def hf_cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("hf-cache"))
