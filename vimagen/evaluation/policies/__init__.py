"""Policies for `vimagen eval`: names registered as entry points, each factory imported only when used.

A spec is `name` or `name:ARG` (`openai:http://127.0.0.1:8000/v1`, `litevlp:/path/ckpt`), or `package.module:fn`
for a user's own policy (`fn(request) -> str`). The names are the entry points of the group `vimagen.policies`
(ours are in pyproject.toml); a package registers its own the same way, in its own pyproject.toml:

    [project.entry-points."vimagen.policies"]
    mypolicy = "mypackage.policy:make_policy"

A factory is called `factory(arg, **options)` (options: `model`,
`seed`, `timeout`, `retries`, ...; a factory takes what it needs and ignores the rest via **options) and returns a
policy: a callable `Request -> str`, optionally with `close()`.
"""
from __future__ import annotations

import functools
import importlib
import os
import sys
from importlib.metadata import EntryPoint, entry_points

from converters.formats import D_INBC
from vimagen.evaluation.policies.base import OracleHint, Policy, PolicyError, PolicyUnreachable, Request

ENTRY_POINTS = "vimagen.policies"  # the entry-point group of the policies' factories
TAKES_NO_ARG = ("oracle", "detector-oracle")
EXTRA_HINT = {"litevlp": "install the train extra: pip install -e '.[train]'",
              "transformers": "install the train extra: pip install -e '.[train]'",
              "openai": "install the openai client: pip install openai"}

__all__ = ["ENTRY_POINTS", "OracleHint", "Policy", "PolicyError", "Request", "check_policy", "load_policy",
           "registered", "request_defaults", "resolve_request_options", "split_spec", "PolicyUnreachable"]
REQUEST_DEFAULTS = {"format": D_INBC, "image_order": "collection", "max_history": 4}
OPTION_FLAGS = {"format": "--format", "image_order": "--image-order", "max_history": "--max-history"}


@functools.cache
def registered() -> dict[str, EntryPoint]:
    """The policies the installed packages register: name -> entry point (`package.module:factory`)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINTS)}


def split_spec(spec: str) -> tuple[str, str | None]:
    """(name, ARG) of `name` or `name:ARG`; ARG may itself hold colons (URLs)."""
    name, sep, arg = spec.strip().partition(":")
    return name, (arg if sep else None)


def _import(target: str, what: str, hint: str | None):
    module, _, attr = target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ImportError as err:
        fix = hint or f"check that module {module!r} is installed and importable"
        raise PolicyError(f"policy {what!r} cannot be loaded ({err}); {fix}") from None
    except (Exception, SystemExit) as err:  # noqa: BLE001 - the user's module fails as it is imported
        where = f" ({err.filename}, line {err.lineno})" if isinstance(err, SyntaxError) else ""
        raise PolicyError(f"policy {what!r}: importing module {module!r} failed ({type(err).__name__}: "
                          f"{getattr(err, 'msg', None) or err}{where}); fix the module") from None
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise PolicyError(f"policy {what!r}: module {module!r} has no {attr!r}") from None


def check_policy(spec: str, **options) -> None:
    """Fail early, before any output is written, on a policy that cannot be built: the factory must import, and
    a factory module's optional `check(arg, **options)` (e.g. is the server reachable) must pass. Raises
    PolicyError."""
    name, arg = split_spec(spec)
    _no_arg(name, arg)
    if name in registered():
        check = getattr(_factory_module(name), "check", None)
        if check is not None:
            check(arg, **options)
    else:
        _resolve_callable(spec, name, arg)


def request_defaults(spec: str) -> tuple[dict, str] | None:
    """What the policy says its requests should be (a checkpoint's training format), from a factory module's
    optional `request_defaults(arg)`: ({format, image_order, max_history}, a phrase naming the source) or None."""
    name, arg = split_spec(spec)
    if name not in registered():
        return None
    fn = getattr(_factory_module(name), "request_defaults", None)
    return fn(arg) if fn is not None else None


def resolve_request_options(spec: str, given: dict, force: bool = False) -> tuple[dict, str | None]:
    """The request options of an evaluation: those given (None: not given), else the policy's own defaults, else
    REQUEST_DEFAULTS. A given option that differs from what the policy was trained on is refused (PolicyError,
    one line) unless `force`. Returns the options and a note saying where they came from (None if nowhere)."""
    found = request_defaults(spec)
    trained, source = found if found else ({}, None)
    differs = [k for k, v in given.items() if v is not None and k in trained and trained[k] != v]
    if differs and not force:
        what = " and ".join(f"{OPTION_FLAGS[k]} {given[k]}" for k in differs)
        raise PolicyError(f"{source}, but {what} was given; drop it to evaluate as trained, or add --force-format")
    out = {k: given[k] if given.get(k) is not None else trained.get(k, REQUEST_DEFAULTS[k]) for k in REQUEST_DEFAULTS}
    note = None
    if source:
        note = f"{source}: evaluating with " + (f"--force-format ({', '.join(OPTION_FLAGS[k] for k in differs)})"
                                                if differs else "its request layout")
    return out, note


def _factory(name: str):
    """The factory registered as `name` (imported now); PolicyError with the install hint when it cannot be."""
    return _import(registered()[name].value, name, EXTRA_HINT.get(name))


def _factory_module(name: str):
    """The module of a registered factory, where its optional `check` and `request_defaults` live."""
    _factory(name)
    return importlib.import_module(registered()[name].module)


def _no_arg(name: str, arg: str | None) -> None:
    if name in TAKES_NO_ARG and arg is not None:
        raise PolicyError(f"policy {name} takes no argument (got {name}:{arg}); write --policy {name}")


def _resolve_callable(spec: str, name: str, arg: str | None):
    if not name:
        raise PolicyError("--policy is empty; give oracle, detector-oracle, openai:URL or module:callable")
    if arg is not None and ("." in name or arg.isidentifier()):
        _working_directory_importable()
        fn = _import(f"{name}:{arg}", spec, None)
        if not callable(fn):
            raise PolicyError(f"policy {spec!r} is not callable")
        return fn
    if not registered():
        raise PolicyError(f"unknown policy {spec!r}: no policy is registered (the entry points of "
                          f"{ENTRY_POINTS!r}); install vimagen (pip install -e .) or give module:callable")
    raise PolicyError(f"unknown policy {spec!r}; choose {', '.join(registered())} "
                      "(openai:URL, litevlp:CHECKPOINT, transformers:PATH) or give module:callable")


def _working_directory_importable() -> None:
    """`--policy mypol:act` next to mypol.py imports it, as `python -m vimagen` would (a console script's sys.path
    starts at its own bin directory); spawned workers inherit the parent's sys.path."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)


def load_policy(spec: str, **options) -> Policy:
    """Build the policy that `spec` names. Raises PolicyError (one line) for an unknown or unloadable policy."""
    name, arg = split_spec(spec)
    _no_arg(name, arg)
    if name in registered():
        return _factory(name)(arg, **options)
    fn = _resolve_callable(spec, name, arg)
    timeout = options.get("timeout")
    if timeout is None:
        return fn
    from vimagen.evaluation.policies.timed import TimedPolicy

    return TimedPolicy(fn, timeout)  # --timeout holds for in-process policies too
