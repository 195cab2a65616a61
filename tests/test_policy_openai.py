"""The `openai:URL` policy end to end against a small OpenAI-compatible server started here on 127.0.0.1: oracle
answers, garbage (parse failures recorded), a server that times out and one that answers HTTP 500."""
import base64
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from typer.testing import CliRunner

from vimagen.cli import app
from vimagen.evaluation.loop import EvalOptions, evaluate_episode
from vimagen.evaluation.policies import PolicyError, load_policy
from vimagen.evaluation.policies.openai_chat import IMAGE_TAG

EPISODES = [("rotate", "L1", 200_000), ("visual_manipulation", "L1", 200_001), ("follow_order", "L2", 200_000)]


class Handler(BaseHTTPRequestHandler):
    def log_message(self, *args):  # keep the test output clean
        pass

    def _send(self, code: int, body: dict) -> None:
        data = json.dumps(body).encode()
        try:
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)
        except OSError:  # the client gave up (timeout test)
            pass

    def do_GET(self):
        if self.path.endswith("/models"):
            self._send(200, {"object": "list", "data": [{"id": "tiny", "object": "model", "created": 0,
                                                         "owned_by": "test"}]})
        else:
            self._send(404, {"error": {"message": "not found"}})

    def do_POST(self):
        server = self.server
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        server.requests.append(body)
        if server.mode == "error":
            return self._send(500, {"error": {"message": "boom", "type": "server_error"}})
        if server.mode == "slow":
            time.sleep(3)
        parts = body["messages"][0]["content"]
        text = "".join(p["text"] for p in parts if p["type"] == "text")
        server.images.append([p["image_url"]["url"] for p in parts if p["type"] == "image_url"])
        answer = server.answers.get(text, "unknown request") if server.mode == "oracle" else "no idea, sorry"
        self._send(200, {"id": "c", "object": "chat.completion", "created": 0, "model": body["model"],
                         "choices": [{"index": 0, "finish_reason": "stop",
                                      "message": {"role": "assistant", "content": answer}}]})


@pytest.fixture
def server():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.daemon_threads = True
    httpd.mode, httpd.answers, httpd.requests, httpd.images = "oracle", {}, [], []
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield httpd
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def oracle_answers(world):
    """The oracle's answer to every request of EPISODES, keyed by the request's text without image tags."""
    oracle = load_policy("oracle")
    answers = {}

    class Recorder:
        uses_oracle = True

        def __call__(self, request):
            answers[IMAGE_TAG.sub("", request.human)] = answer = oracle(request)
            return answer

    for task, partition, seed in EPISODES:
        assert evaluate_episode(world, task, partition, seed, Recorder(), EvalOptions()).success
    return answers


def url(httpd) -> str:
    return f"http://127.0.0.1:{httpd.server_address[1]}/v1"


def test_served_oracle_answers_succeed(world, server, oracle_answers):
    server.answers = oracle_answers
    policy = load_policy(f"openai:{url(server)}", timeout=5, retries=0)
    assert policy.model == "tiny"  # the server's first model when --model is not given
    for task, partition, seed in EPISODES:
        result = evaluate_episode(world, task, partition, seed, policy, EvalOptions())
        assert result.success and result.parse_failures == 0, result.failure
    policy.close()
    body = server.requests[0]
    assert body["temperature"] == 0 and body["model"] == "tiny"
    assert all(len(images) == 1 for images in server.images)  # d-inbc: the current view, at its <image0> tag
    png = base64.b64decode(server.images[0][0].split(",", 1)[1])
    assert server.images[0][0].startswith("data:image/png;base64,") and png[:4] == b"\x89PNG"


def test_cli_eval_with_workers_against_the_server(server, oracle_answers, tmp_path):
    server.answers = oracle_answers
    out = tmp_path / "served"
    result = CliRunner().invoke(app, ["eval", "--policy", f"openai:{url(server)}", "--model", "tiny",
                                      "--partitions", "L1", "--tasks", "rotate,visual_manipulation", "--episodes", "2",
                                      "--workers", "2", "--timeout", "5", "--retries", "0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())["partitions"]["L1"]
    # seeds 200000 (rotate) and 200001 (visual_manipulation) were recorded; the others get "unknown request"
    assert summary["tasks"]["rotate"]["successes"] >= 1 and summary["tasks"]["visual_manipulation"]["successes"] >= 1
    assert summary["parse_failures"] == summary["episodes"] - summary["successes"]


def test_garbage_answers_are_recorded_parse_failures(world, server):
    server.mode = "garbage"
    policy = load_policy(f"openai:{url(server)}", model="tiny", timeout=5, retries=0)
    result = evaluate_episode(world, "rotate", "L1", 200_000, policy, EvalOptions())
    assert not result.success and result.parse_failures == 1
    assert result.steps[0].answer == "no idea, sorry" and result.failure.startswith("parse failure at step 1")


def test_a_server_that_times_out_fails_the_episode_quickly(world, server):
    server.mode = "slow"
    policy = load_policy(f"openai:{url(server)}", model="tiny", timeout=0.5, retries=0)
    t0 = time.perf_counter()
    result = evaluate_episode(world, "rotate", "L1", 200_000, policy, EvalOptions())
    assert time.perf_counter() - t0 < 2.5
    assert not result.success and "did not answer within the timeout" in result.failure


def test_http_500_is_retried_then_recorded(world, server):
    server.mode = "error"
    policy = load_policy(f"openai:{url(server)}", model="tiny", timeout=2, retries=1)
    result = evaluate_episode(world, "rotate", "L1", 200_000, policy, EvalOptions())
    assert not result.success and "answered HTTP 500 (after 1 retries)" in result.failure
    assert len(server.requests) == 2  # the first try and one retry


def test_bad_server_settings_are_one_line(server):
    with pytest.raises(PolicyError, match="needs the server's URL"):
        load_policy("openai")
    with pytest.raises(PolicyError, match="not an http"):
        load_policy("openai:127.0.0.1:8000")
    with pytest.raises(PolicyError, match="does not serve model 'big'"):
        from vimagen.evaluation.policies import check_policy

        check_policy(f"openai:{url(server)}", model="big")


def test_images_go_where_their_tags_stood():
    import numpy as np

    from converters.scenes import Detections
    from vimagen.evaluation.policies.base import Request
    from vimagen.evaluation.policies.openai_chat import message_content

    images = (np.zeros((128, 256, 3), np.uint8), np.full((128, 256, 3), 255, np.uint8))
    request = Request("x_0", "litevlp-m", "rotate", "L1", 0, 0, "<task>Do it.</task>\nNow: <image1>\nthen <image0>\n",
                      images, ("goal", "current"), Detections({}, {}))
    parts = message_content(request)
    assert [p["type"] for p in parts] == ["text", "image_url", "text", "image_url"]
    assert parts[0]["text"] == "<task>Do it.</task>\nNow: " and parts[2]["text"] == "then "
    second = base64.b64decode(parts[1]["image_url"]["url"].split(",", 1)[1])
    assert second != base64.b64decode(parts[3]["image_url"]["url"].split(",", 1)[1])
