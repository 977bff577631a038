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

os.environ['ROS_DOMAIN_ID'] = str(os.environ.get('CC_TEST_DOMAIN_ID') or (10 + os.getpid() % 90))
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
