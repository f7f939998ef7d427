"""The openai teacher against a real chat-completions server on 127.0.0.1 (started by the test)."""

from __future__ import annotations

import pytest

from autodrive_p3.data.cot import CotChecks, synthesize
from autodrive_p3.data.cot.openai_teacher import OpenAITeacher

from .fakes import ChatServer, echo_answer, make_sample, openai_cfg, prompt_of


def good(n, body):
    return 200, echo_answer(prompt_of(body)), 0.0


def run(tmp_path, behave, n_samples=1, max_attempts=2, **cfg):
    samples = [make_sample(i, frames_dir=tmp_path) for i in range(n_samples)]
    with ChatServer(behave) as server:
        teacher = OpenAITeacher(openai_cfg(server.url, **cfg), tmp_path / "cache", image_root=tmp_path, progress=False)
        result = synthesize(samples, teacher, CotChecks(max_attempts=max_attempts))
    return result, teacher, server


def test_good_answer(tmp_path, monkeypatch):
    # two stages per sample, the frame as a data URL, the key as a bearer token, tokens counted
    monkeypatch.setenv("P3_TEST_TEACHER_KEY", "sk-test-123")
    result, teacher, server = run(tmp_path, good, n_samples=3)
    assert len(result.kept) == 3 and result.report["pass_rate"] == 1.0
    assert len(server.requests) == 6 and set(server.auth) == {"Bearer sk-test-123"}
    image = server.requests[0]["messages"][0]["content"][0]
    assert image["type"] == "image_url" and image["image_url"]["url"].startswith("data:image/jpeg;base64,")
    assert server.requests[0]["model"] == "teacher" and server.requests[0]["temperature"] == 0.7
    assert result.report["prompt_tokens"] == 600 and result.report["completion_tokens"] == 300
    assert "sk-test" not in repr(teacher) and "sk-test" not in str(teacher.stats)


def test_500_then_success(tmp_path):
    # a 5xx is retried with backoff inside one attempt; the sample is kept on the first attempt
    result, teacher, server = run(tmp_path, lambda n, b: (500, None, 0.0) if n == 0 else good(n, b))
    assert len(result.kept) == 1 and teacher.stats["retries"] == 1 and len(server.requests) == 3
    assert result.report["failed_attempts_by_reason"] == {}


def test_timeout_then_regenerated(tmp_path):
    # a request slower than timeout_s fails the attempt (no retries left); the next attempt succeeds
    result, teacher, server = run(tmp_path, lambda n, b: (200, "late", 3.0) if n == 0 else good(n, b),
                                  timeout_s=1.0, max_retries=0)  # fmt: skip
    assert len(result.kept) == 1
    assert result.report["failed_attempts_by_reason"] == {"teacher:timeout": 1}


def test_persistent_timeout_is_dropped(tmp_path):
    result, _, _ = run(tmp_path, lambda n, b: (200, "late", 1.5), timeout_s=0.5, max_retries=0)
    assert result.kept == [] and result.report["dropped_by_reason"] == {"teacher:timeout": 1}


def test_malformed_answer_is_dropped(tmp_path):
    # prose instead of tags on every attempt: dropped and counted as a perception format failure
    result, _, server = run(tmp_path, lambda n, b: (200, "The car is ahead.", 0.0), max_attempts=3)
    assert result.kept == [] and result.report["dropped_by_reason"] == {"perception:format": 1}
    assert len(server.requests) == 3  # regenerated up to max_attempts


def test_non_json_response_and_4xx(tmp_path):
    # an unreadable body and a 400 fail at once (not retried)
    result, teacher, server = run(tmp_path, lambda n, b: (200, "<<not json>>", 0.0) if n == 0 else (400, None, 0.0))
    assert result.kept == [] and result.report["dropped_by_reason"] == {"teacher:http_400": 1}
    assert result.report["failed_attempts_by_reason"] == {"teacher:bad_response": 1, "teacher:http_400": 1}
    assert teacher.stats["retries"] == 0


def test_answer_contradicting_labels(tmp_path):
    # stage 2 flips an action: the chain fails verification and the sample is dropped
    def flipped(n, body):
        text = echo_answer(prompt_of(body))
        return 200, text.replace('"action": "stop"', '"action": "right"'), 0.0

    result, _, _ = run(tmp_path, flipped)
    assert result.kept == [] and result.report["dropped_by_reason"] == {"prediction:actions": 1}


def test_cache_prevents_repeated_requests(tmp_path):
    # a rerun with the same inputs reads every response from the cache: zero requests
    first, _, server1 = run(tmp_path, good, n_samples=2)
    again, teacher, server2 = run(tmp_path, good, n_samples=2)
    assert len(server1.requests) == 4 and len(server2.requests) == 0
    assert teacher.stats["cache_hits"] == 4 and again.report["cached_responses"] == 4
    assert [s.think_planning for s in again.kept] == [s.think_planning for s in first.kept]


def test_missing_frame_is_a_counted_failure(tmp_path):
    samples = [make_sample(0)]  # no frame written
    with ChatServer(good) as server:
        teacher = OpenAITeacher(openai_cfg(server.url), None, image_root=tmp_path, progress=False)
        result = synthesize(samples, teacher, CotChecks(max_attempts=1))
    assert result.kept == [] and next(iter(result.dropped.values())).startswith("teacher:image:")
    assert server.requests == []


@pytest.mark.parametrize("status", [429, 503])
def test_retry_statuses(tmp_path, status):
    result, teacher, _ = run(tmp_path, lambda n, b: (status, None, 0.0) if n < 2 else good(n, b))
    assert len(result.kept) == 1 and teacher.stats["retries"] == 2
