"""The C allocator's settings for training (sb3_demaddpg.common.memory) and the runner that applies them."""

import sys

import pytest

from sb3_demaddpg.common import memory
from sb3_demaddpg.experiments import RunSpec, run, runner


class FakeLibc:
    """A C library whose ``mallopt`` records its calls and answers ``answer``."""

    def __init__(self, answer: int = 1) -> None:
        self.calls: list[tuple[int, int]] = []
        self.answer = answer

        def mallopt(param: int, value: int) -> int:
            self.calls.append((param, value))
            return self.answer

        self.mallopt = mallopt


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt is a Linux function")
def test_retain_freed_memory_applies_on_this_linux_machine():
    # the real C library: both settings are within glibc's limits, so mallopt accepts them (twice over: it is idempotent)
    assert memory.retain_freed_memory() is True
    assert memory.retain_freed_memory() is True


def test_retain_freed_memory_sets_both_thresholds(monkeypatch):
    libc = FakeLibc()
    monkeypatch.setattr(memory.sys, "platform", "linux")
    monkeypatch.setattr(memory.ctypes, "CDLL", lambda name: libc)
    assert memory.retain_freed_memory() is True
    assert libc.calls == [(memory.M_MMAP_THRESHOLD, 32 * 1024 * 1024), (memory.M_TRIM_THRESHOLD, 1024**3)]
    assert memory.TRIM_THRESHOLD > memory.MMAP_THRESHOLD  # a block freed below the threshold is never trimmed at once


def test_retain_freed_memory_says_when_it_changes_nothing(monkeypatch):
    refused = FakeLibc(answer=0)
    monkeypatch.setattr(memory.sys, "platform", "linux")
    monkeypatch.setattr(memory.ctypes, "CDLL", lambda name: refused)
    assert memory.retain_freed_memory() is False
    monkeypatch.setattr(memory.ctypes, "CDLL", lambda name: object())  # a C library without mallopt (musl)
    assert memory.retain_freed_memory() is False
    monkeypatch.setattr(memory.sys, "platform", "darwin")
    monkeypatch.setattr(memory.ctypes, "CDLL", lambda name: pytest.fail("no C library is loaded off Linux"))
    assert memory.retain_freed_memory() is False


@pytest.mark.parametrize("retain", [True, False])
def test_the_runner_retains_freed_memory_unless_told_not_to(tmp_path, monkeypatch, retain):
    calls = []
    monkeypatch.setattr(runner, "retain_freed_memory", lambda: calls.append(1) or True)
    spec = RunSpec("random", seed=0, budget=0, eval_interval=10, env_kwargs={"n_uavs": 3, "max_steps": 5}, eval_episodes=2)
    run(spec, tmp_path, retain_memory=retain)
    assert calls == ([1] if retain else [])
