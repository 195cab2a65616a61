"""`openai:URL`: a model served behind an OpenAI-compatible chat-completions endpoint (vLLM, SGLang, LMDeploy, TGI).

Each request becomes one user message: the human turn cut at its image tags (`<image0>`, ...), each tag replaced by
its image as a base64 PNG data URL, so the images sit where the training text put them; `system_prompt`, when
given, goes first as a system message. Temperature 0, at most `max_tokens` answer tokens; the API key is
`api_key` (`--api-key`), else $OPENAI_API_KEY, else "EMPTY" (what local servers accept). The official `openai` client does the HTTP, the timeout (`timeout` seconds per try)
and the retries with backoff (`retries`, on connection errors, timeouts, 429 and 5xx). A request that still fails
raises PolicyError: `vimagen eval` records it as the episode's failure and goes on. Several requests are in flight
with `--workers N` (one policy per worker process; the steps of one episode are sequential by nature).
"""
from __future__ import annotations

import base64
import math
import os
import re
from collections.abc import Callable

from vimagen.evaluation.policies.base import PolicyError, PolicyUnreachable, Request
from vimagen.recorder import encode_png

IMAGE_TAG = re.compile(r"<image(\d+)>\n?")
CHECK_TIMEOUT = 10.0
MAX_RETRIES = 10  # with the client's backoff, at most a few minutes per request


def _client(url: str, timeout: float, retries: int, api_key: str | None = None):
    import openai

    return openai.OpenAI(base_url=url, api_key=api_key or os.environ.get("OPENAI_API_KEY") or "EMPTY",
                         timeout=timeout, max_retries=retries)


def check_limits(timeout, retries) -> None:
    """--timeout and --retries that bound a request's time. Raises PolicyError."""
    if timeout is None or not math.isfinite(timeout) or timeout <= 0:
        raise PolicyError(f"--timeout must be a finite number of seconds > 0 (got {timeout})")
    if retries is None or not 0 <= retries <= MAX_RETRIES:
        raise PolicyError(f"--retries must be between 0 and {MAX_RETRIES} (got {retries})")


def _need_url(arg: str | None) -> str:
    if not arg:
        raise PolicyError("policy openai needs the server's URL: --policy openai:http://HOST:PORT/v1")
    if not arg.startswith(("http://", "https://")):
        raise PolicyError(f"policy openai: {arg!r} is not an http(s) URL; write openai:http://HOST:PORT/v1")
    return arg.rstrip("/")


def served_models(url: str, timeout: float = CHECK_TIMEOUT, api_key: str | None = None) -> list[str]:
    """The model names the server lists. Raises PolicyError (one line) when it cannot be reached."""
    import openai

    client = _client(url, min(timeout, CHECK_TIMEOUT), 0, api_key)
    try:
        return [m.id for m in client.models.list()]
    except (ValueError, TypeError, AttributeError) as err:  # a reply that is not the models list (JSON)
        raise PolicyError(f"the server at {url} answered GET /models with something that is not a models list "
                          f"({type(err).__name__}); check the URL (it usually ends in /v1)") from None
    except openai.APIConnectionError as err:
        raise PolicyError(f"cannot reach the OpenAI-compatible server at {url} ({type(err).__name__}: "
                          f"{err}); start it or fix the URL") from None
    except openai.APIStatusError as err:
        raise PolicyError(f"the server at {url} answered {err.status_code} to GET /models; check the URL "
                          "(it usually ends in /v1)") from None
    finally:
        client.close()


def check(arg: str | None, model: str | None = None, timeout: float = 60.0, retries: int = 2,
          api_key: str | None = None, **options) -> None:
    url = _need_url(arg)
    check_limits(timeout, retries)
    models = served_models(url, timeout, api_key)
    if model is not None and models and model not in models:
        raise PolicyError(f"the server at {url} does not serve model {model!r}; it serves {', '.join(models)}")
    if model is None and not models:
        raise PolicyError(f"the server at {url} lists no model; name one with --model")


def tagged_parts(human: str, n_images: int, image_part: Callable[[int], dict], request_id: str = "") -> list[dict]:
    """A human turn as chat message parts: its text pieces, and `image_part(k)` where the tag <imagek> stood (the
    newline after a tag goes: InternVL's chat templates write one after every image part). Raises PolicyError for
    a tag with no image."""
    parts: list[dict] = []
    pos = 0
    for m in IMAGE_TAG.finditer(human):
        if m.start() > pos:
            parts.append({"type": "text", "text": human[pos:m.start()]})
        k = int(m.group(1))
        if k >= n_images:
            raise PolicyError(f"request {request_id} names <image{k}> but has {n_images} images")
        parts.append(image_part(k))
        pos = m.end()
    if pos < len(human):
        parts.append({"type": "text", "text": human[pos:]})
    return parts


def message_content(request: Request) -> list[dict]:
    """The user message's parts: text pieces and images (PNG data URLs) in the order of the human turn's image
    tags."""

    def image_url(k: int) -> dict:
        data = base64.b64encode(encode_png(request.images[k])).decode("ascii")
        return {"type": "image_url", "image_url": {"url": f"data:image/png;base64,{data}"}}

    return tagged_parts(request.human, len(request.images), image_url, request.id)


class OpenAIChatPolicy:
    """Asks `model` at `url` for each step's answer."""

    def __init__(self, url: str, model: str, timeout: float = 60.0, retries: int = 2, max_tokens: int = 256,
                 seed: int | None = None, system_prompt: str = "", api_key: str | None = None):
        self.url, self.model, self.max_tokens, self.seed = url, model, max_tokens, seed
        self.system = [{"role": "system", "content": system_prompt}] if system_prompt else []
        self.client = _client(url, timeout, retries, api_key)

    def __call__(self, request: Request) -> str:
        import openai

        try:
            completion = self.client.chat.completions.create(
                model=self.model, messages=[*self.system, {"role": "user", "content": message_content(request)}],
                temperature=0, max_tokens=self.max_tokens, seed=self.seed)
        except openai.APITimeoutError:
            raise PolicyUnreachable(f"{self.url} did not answer within the timeout ({self.client.timeout} s, "
                              f"{self.client.max_retries} retries)") from None
        except openai.APIConnectionError as err:
            raise PolicyUnreachable(f"lost the connection to {self.url} ({err})") from None
        except openai.APIStatusError as err:
            raise PolicyError(f"{self.url} answered HTTP {err.status_code} "
                              f"(after {self.client.max_retries} retries)") from None
        if not completion.choices:
            return ""
        return completion.choices[0].message.content or ""

    def close(self) -> None:
        self.client.close()


def make_policy(arg: str | None = None, model: str | None = None, timeout: float = 60.0, retries: int = 2,
                seed: int | None = None, max_tokens: int = 256, system_prompt: str = "", api_key: str | None = None,
                **options) -> OpenAIChatPolicy:
    url = _need_url(arg)
    check_limits(timeout, retries)
    if model is None:
        models = served_models(url, timeout, api_key)
        if not models:
            raise PolicyError(f"the server at {url} lists no model; name one with --model")
        model = models[0]
    return OpenAIChatPolicy(url, model, timeout, retries, max_tokens, seed, system_prompt, api_key)
