"""Suite-wide test set-up: headless rendering, the ROS harness plugin, and a hang watchdog.

A hung test must fail, never hang the suite. pytest-timeout (``timeout`` in pyproject.toml) fails a
test that overruns, with every thread's stack, whenever the main thread still runs Python. A hang
inside C code that holds the GIL (a middleware deadlock) stops every Python thread, pytest-timeout's
included; for that, faulthandler's C watchdog dumps every thread's stack a margin later, and its
relay (tests/watchdog_relay.py) adds the native stacks and ends the run. Each test runs under a frame
whose file name is the test's id, so the dump names the test.
"""
from __future__ import annotations

import faulthandler
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _pytest.runner import runtestprotocol

from facet0_sim.headless import use_headless_gl

use_headless_gl()

pytest_plugins = ("ros_harness",)

_watchdog_output: dict[str, object] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addini("watchdog_margin_s", "s past the timeout before the C watchdog dumps every stack and exits",
                  default="60")


@pytest.hookimpl(trylast=True)
def pytest_configure(config: pytest.Config) -> None:
    """Start the watchdog's relay (tests/watchdog_relay.py) on the real stderr: during a test, fd 2 goes to
    pytest's capture file, which is lost when the run is ended. faulthandler writes its dump to the relay,
    which adds the native stacks, ends the run and prints a summary last, where a CI log's tail shows it."""
    capture = config.pluginmanager.getplugin("capturemanager")
    if capture is not None:
        capture.suspend_global_capture()
    try:
        relay = subprocess.Popen([sys.executable, str(Path(__file__).with_name("watchdog_relay.py")), str(os.getpid())],
                                 stdin=subprocess.PIPE, stdout=sys.__stderr__, stderr=sys.__stderr__)
    finally:
        if capture is not None:
            capture.resume_global_capture()
    _watchdog_output["relay"] = relay
    _watchdog_output["file"] = relay.stdin


def pytest_unconfigure(config: pytest.Config) -> None:
    relay = _watchdog_output.pop("relay", None)
    if relay is not None:
        relay.stdin.close()  # end of input: the relay exits (later, if a forked child still holds the pipe)


def _watchdog_limit_s(item: pytest.Item) -> float:
    marker = item.get_closest_marker("timeout")
    timeout = float(marker.args[0]) if marker and marker.args else float(item.config.getini("timeout") or 0.0)
    return timeout + float(item.config.getini("watchdog_margin_s")) if timeout > 0 else 0.0


def _named_frame(nodeid: str) -> object:
    """A function ``run(f) -> f()`` whose frame shows ``<test NODEID>`` as its file in a stack dump."""
    namespace: dict = {}
    exec(compile("def run(f):\n    return f()\n", f"<test {nodeid}>", "exec"), namespace)
    return namespace["run"]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool:
    """pytest's own protocol, run under the watchdog and a frame named after the test."""
    limit_s = _watchdog_limit_s(item)
    relay = _watchdog_output.get("relay")
    relayed = relay is not None and relay.poll() is None  # without a relay, faulthandler itself ends the run
    if limit_s > 0:
        faulthandler.dump_traceback_later(limit_s, exit=not relayed,
                                          file=_watchdog_output["file"] if relayed else sys.__stderr__)
    try:
        item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        _named_frame(item.nodeid)(lambda: runtestprotocol(item, nextitem=nextitem))
        item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    finally:
        if limit_s > 0:
            faulthandler.cancel_dump_traceback_later()
    return True
