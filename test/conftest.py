# Copyright 2026 continuum_control maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Shared test set-up.

Every test process gets its own ROS domain and localhost-only discovery, so parallel
runs (and a developer's live graph) never cross. ROS tests use their own ``Context``
(fixture ``ros_context``) and wait on conditions with a deadline (``spin_until``).
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import time

import pytest


def _test_domain() -> int:
    """
    Return this test process's ROS domain.

    ``CC_TEST_DOMAIN_ID`` when set, else 10 + pid % 80. A pytest-xdist worker ``gwN`` takes the
    run's base (from its controller, the worker's parent) plus N: the workers of one run never
    share a domain, and two runs at once differ by their controllers' pids.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    pid = os.getppid() if worker else os.getpid()
    base = int(os.environ.get('CC_TEST_DOMAIN_ID') or (10 + pid % 80))
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    return base + index


os.environ['ROS_DOMAIN_ID'] = str(_test_domain())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def ros_context():
    """Yield a fresh, initialised rclpy Context, shut down after the test."""
    rclpy = pytest.importorskip('rclpy')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def pytest_collection_modifyitems(config, items):
    """
    Keep the tests that share a module's fixture in one pytest-xdist worker.

    A module- or session-scoped fixture of a test module (a recorded run, a set of bags) is then
    computed once, as without xdist; the fault probes that share one run say so themselves
    (``test_faults``). Without xdist the marks do nothing.
    """
    for item in items:
        if item.get_closest_marker('xdist_group'):
            continue
        info = getattr(item, '_fixtureinfo', None)
        for defs in (info.name2fixturedefs.values() if info is not None else ()):
            d = defs[-1]
            if d.scope != 'function' and str(d.baseid).endswith('.py'):
                item.add_marker(pytest.mark.xdist_group(d.baseid))
                break


def spin_until(executor, condition, timeout: float = 10.0, step: float = 0.02) -> bool:
    """Spin ``executor`` until ``condition()`` is true or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
    return bool(condition())


@pytest.fixture
def spin():
    return spin_until


def update_docs_tool():
    """``tools/update_docs.py`` as a module (the generated docs and config files)."""
    path = Path(__file__).resolve().parents[1] / 'tools' / 'update_docs.py'
    spec = importlib.util.spec_from_file_location('update_docs', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
