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
Process supervision pieces without processes.

The supervisor token, the plant's state file, a continued bag, write errors of the bag writer.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path
import subprocess
import sys

from continuum_control.core import params
from continuum_control.core.plants import make_plant
from continuum_control.core.resume import StateFile
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_supervisor_token_names_a_live_process_and_not_a_dead_one():
    from continuum_control.nodes.run import supervisor_alive, supervisor_token

    me = supervisor_token()
    assert me.startswith(f'{os.getpid()}:') and supervisor_alive(me)
    # same PID, another start time: a reused PID is not the supervisor
    assert not supervisor_alive(f'{os.getpid()}:1')
    child = subprocess.Popen([sys.executable, '-c', 'pass'])
    token = supervisor_token(child.pid)
    child.wait()
    assert not supervisor_alive(token)
    assert supervisor_alive('not a pid')  # never stop a node on a malformed value


def test_a_node_stops_when_its_supervisor_is_gone():
    """A child told that a dead process supervises it stops by itself (SIGTERM)."""
    from continuum_control.nodes.run import SUPERVISOR_ENV, supervisor_token

    gone = subprocess.Popen([sys.executable, '-c', 'pass'])
    token = supervisor_token(gone.pid)
    gone.wait()
    code = ('import time\nfrom continuum_control.nodes.run import SupervisorWatch\n'
            'SupervisorWatch(poll=0.05).start()\ntry:\n    time.sleep(30)\n'
            'except KeyboardInterrupt:\n    pass\n')
    env = dict(os.environ, **{SUPERVISOR_ENV: token})
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    proc = subprocess.run([sys.executable, '-c', 'import signal, sys\n'
                           'signal.signal(signal.SIGTERM, signal.default_int_handler)\n'
                           + code], env=env, capture_output=True, text=True, timeout=25)
    assert 'is gone: stopping' in proc.stderr, proc.stderr


@pytest.mark.parametrize('plant', ['surrogate', 'mechanics'])
def test_the_plant_state_file_resumes_the_same_trajectory(tmp_path, plant):
    cfg = params.validate({'plant': plant, 'tip_noise': 1e-4, 'delay_steps': 2})
    a = make_plant(cfg)
    a.reset()
    sf = StateFile(tmp_path / 'plant.state', cfg)
    rng = np.random.default_rng(3)
    for k in range(1, 40):
        m = a.step(rng.normal(0, 1e-4, 3))
        sf.save(k, a, m)
    sf.close()
    got, why = StateFile(tmp_path / 'plant.state', cfg).load(lambda: make_plant(cfg))
    assert got is not None, why
    k, b, mb = got
    assert k == 39 and np.array_equal(mb.x, m.x)
    for _ in range(20):  # noise, delay line and state continue identically
        dy = rng.normal(0, 1e-4, 3)
        xa, xb = a.step(dy), b.step(dy)
        assert np.array_equal(xa.x, xb.x) and np.array_equal(xa.tau, xb.tau)
    other = params.validate({'plant': plant})
    got, why = StateFile(tmp_path / 'plant.state', other).load(lambda: make_plant(other))
    assert got is None and 'another configuration' in why


def test_a_torn_state_save_leaves_the_previous_state(tmp_path):
    cfg = params.validate({})
    p = make_plant(cfg)
    p.reset()
    sf = StateFile(tmp_path / 's', cfg)
    for k in range(1, 6):
        sf.save(k, p, p.step(np.full(3, 1e-5)))
    sf.close()
    raw = bytearray((tmp_path / 's').read_bytes())
    # the newest save (5, odd: the second slot) half written
    raw[sf.slot + 40:sf.slot + 80] = b'\0' * 40
    (tmp_path / 's').write_bytes(bytes(raw))
    got, _ = StateFile(tmp_path / 's', cfg).load(lambda: make_plant(cfg))
    assert got is not None and got[0] == 4


def _string(i: int) -> bytes:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    return serialize_message(String(data=f'm{i}'))


def test_a_continued_bag_lists_every_file_and_sums_the_counts(tmp_path):
    pytest.importorskip('rclpy')
    from continuum_control.bag import BagError, BagSink, reader

    bag = tmp_path / 'run'
    s = BagSink(bag, flush_period=0.1, fsync=False)
    s.add_topic('/a', 'std_msgs/msg/String', [])
    for i in range(10):
        s.write('/a', _string(i), 1000 + i)
    s.flush()                            # then killed: never closed
    with pytest.raises(BagError, match='holds a bag'):
        BagSink(bag)
    s2 = BagSink(bag, append=True, flush_period=0.1, fsync=False)
    s2.add_topic('/b', 'std_msgs/msg/String', [])
    for i in range(5):
        s2.write('/b', _string(i), 2000 + i)
    s2.close()
    assert sorted(p.name for p in bag.glob('*.mcap')) == ['run_0.mcap', 'run_1.mcap']
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['run_0.mcap', 'run_1.mcap']
    assert [f['message_count'] for f in info['files']] == [10, 5]
    assert info['message_count'] == 15
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == {'/a': 10, '/b': 5}
    assert info['starting_time']['nanoseconds_since_epoch'] == 1000
    assert info['duration']['nanoseconds'] == 2004 - 1000
    assert reader.load(bag, warn=False).counts == {'/a': 10, '/b': 5}


def test_an_io_error_fails_the_sink_and_keeps_the_last_commit(tmp_path, monkeypatch):
    pytest.importorskip('rclpy')
    from continuum_control.bag import BagSink, reader
    from continuum_control.bag.writer import BagWriteError

    s = BagSink(tmp_path / 'b', compression='none', flush_period=1.0, fsync=False)
    s.add_topic('/a', 'std_msgs/msg/String', [])
    for i in range(30):
        s.write('/a', _string(i), 1000 + i)
    s.flush()
    real = os.pwrite

    def eio(fd, data, off):
        real(fd, bytes(data[:len(data) // 2]), off)  # half of it, then the error
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, 'pwrite', eio)
    s.write('/a', _string(99), 5000)
    with pytest.raises(BagWriteError, match='Input/output error'):
        s.flush()
    with pytest.raises(BagWriteError):
        s.write('/a', _string(100), 5001)
    monkeypatch.setattr(os, 'pwrite', real)
    s.close()
    assert reader.load(tmp_path / 'b', warn=False).counts == {'/a': 30}


def test_bringup_fails_a_dead_node_past_its_restarts_or_with_a_bad_configuration():
    from continuum_control import bringup

    class Dead:

        def __init__(self, name, code):
            self.name = name
            self.popen = type('P', (), {'returncode': code})()

    assert bringup._no_restart(Dead('plant', -9), 0, 3) == ''
    assert bringup._no_restart(Dead('controller', 0), 2, 3) == ''
    assert 'not restarted' in bringup._no_restart(Dead('plant', -9), 3, 3)
    assert 'bad configuration' in bringup._no_restart(Dead('trajectory', 2), 0, 3)
    assert 'cannot be written' in bringup._no_restart(Dead('recorder', 3), 0, 3)
    args = bringup.make_parser().parse_args(['--max-restarts', '0'])
    assert args.max_restarts == 0
