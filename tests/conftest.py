"""Suite-wide test set-up: headless rendering, the ROS harness plugin, and a hang watchdog.

A hung test must fail, never hang the suite. pytest-timeout (``timeout`` in pyproject.toml) fails a
test that overruns, with every thread's stack, whenever the main thread still runs Python. A hang
inside C code that holds the GIL (a middleware deadlock) stops every Python thread, pytest-timeout's
included; for that, faulthandler's C watchdog dumps every thread's stack and exits the run a margin
later. Each test runs under a frame whose file name is the test's id, so the dump names the test.
"""
from __future__ import annotations

import faulthandler
import os
import sys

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
    """Keep a handle on the real stderr: during a test, fd 2 goes to pytest's capture file, which is
    lost when the watchdog exits the process."""
    capture = config.pluginmanager.getplugin("capturemanager")
    if capture is not None:
        capture.suspend_global_capture()
    try:
        _watchdog_output["file"] = os.fdopen(os.dup(sys.__stderr__.fileno()), "w")
    finally:
        if capture is not None:
            capture.resume_global_capture()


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
    if limit_s > 0:
        faulthandler.dump_traceback_later(limit_s, exit=True, file=_watchdog_output["file"])
    try:
        item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        _named_frame(item.nodeid)(lambda: runtestprotocol(item, nextitem=nextitem))
        item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    finally:
        if limit_s > 0:
            faulthandler.cancel_dump_traceback_later()
    return True
