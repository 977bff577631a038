#!/usr/bin/env python3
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
The transport's ceiling for bench_graph.py: a minimal ring of processes.

    python benchmarks/ring.py ROLE [--executor single|events] [--prefix P] [--steps N]
                              [--record]

ROLE is ``plant``, ``estimator``, ``controller`` or ``recorder``. The plant publishes one
``sensor_msgs/JointState`` on ``P/y``; the estimator answers each with one on ``P/j``, the
controller each of those with one on ``P/u``, and the plant each ``u`` with the next ``y``:
one message per hop, three hops per step, nothing else computed. ``recorder`` subscribes
raw (``raw=True``, a trivial callback that only counts the bytes) to all three topics.

The plant waits until the ring (and, with ``--record``, the recorder on all three topics)
is connected, runs ``--steps`` steps after a short warm-up and prints one line
``ring STEPS_PER_S CPU_US_PER_STEP`` (its own CPU); then it publishes an empty ``P/stop``
on which every other role exits. A step without an answer within 1 s is sent again
(its first message can be lost while the estimator and the controller still match
each other); the answer to both counts once. Executors: ``single`` is ``rclpy.spin`` (the standard
``SingleThreadedExecutor``), ``events`` is ``rclpy.experimental.EventsExecutor`` (as in
``continuum_control.nodes.run``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
WARMUP = 50


def _msg(k: int) -> JointState:
    m = JointState()
    m.name = ['q0', 'q1', 'q2']
    m.position = [float(k), 0.0, 0.0]
    m.velocity = [0.0, 0.0, 0.0]
    return m


def _executor(kind: str):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('role', choices=['plant', 'estimator', 'controller', 'recorder'])
    ap.add_argument('--executor', choices=['single', 'events'], default='single')
    ap.add_argument('--prefix', default='ring')
    ap.add_argument('--steps', type=int, default=2000)
    ap.add_argument('--record', action='store_true', help='plant: wait for the recorder')
    args = ap.parse_args(argv)
    rclpy.init()
    node = Node(f'ring_{args.role}')
    p = '/' + args.prefix.strip('/')
    state = {'done': False}

    def stop(_msg=None):
        state['done'] = True

    if args.role == 'estimator':
        pub = node.create_publisher(JointState, p + '/j', QOS)
        node.create_subscription(JointState, p + '/y', pub.publish, QOS)
    elif args.role == 'controller':
        pub = node.create_publisher(JointState, p + '/u', QOS)
        node.create_subscription(JointState, p + '/j', pub.publish, QOS)
    elif args.role == 'recorder':
        got = {'n': 0, 'bytes': 0}

        def take(data: bytes) -> None:
            got['n'] += 1
            got['bytes'] += len(data)
        for t in ('y', 'j', 'u'):
            node.create_subscription(JointState, f'{p}/{t}', take, QOS, raw=True)
    if args.role != 'plant':
        node.create_subscription(Empty, p + '/stop', stop, QOS)
    else:
        pub_y = node.create_publisher(JointState, p + '/y', QOS)
        pub_j = node.create_publisher(JointState, p + '/j', QOS)  # only to count the
        pub_u = node.create_publisher(JointState, p + '/u', QOS)  # recorder's subscriptions
        pub_stop = node.create_publisher(Empty, p + '/stop', QOS)
        n_sub = 2 if args.record else 1
        total = WARMUP + args.steps
        ring = {'k': 0, 't0': None, 'c0': None, 'sent': 0.0}

        def send():
            ring['sent'] = time.monotonic()
            pub_y.publish(_msg(ring['k']))

        def on_u(msg):
            if int(msg.position[0]) != ring['k']:
                return  # the answer to a re-sent step: already counted
            k = ring['k'] = ring['k'] + 1
            if k == WARMUP:
                ring['t0'] = time.perf_counter()
                t = os.times()
                ring['c0'] = t.user + t.system
            if k >= total:
                dt = time.perf_counter() - ring['t0']
                t = os.times()
                cpu = (t.user + t.system - ring['c0']) / args.steps * 1e6
                print(f'ring {args.steps / dt:.1f} {cpu:.1f}', flush=True)
                state['done'] = True
                return
            send()
        node.create_subscription(JointState, p + '/u', on_u, QOS)
    ex = _executor(args.executor)
    ex.add_node(node)
    try:
        if args.role == 'plant':
            deadline = time.monotonic() + 60
            while (pub_y.get_subscription_count() < n_sub
                   or pub_j.get_subscription_count() < n_sub
                   or pub_u.get_subscription_count() < n_sub
                   or node.count_publishers(p + '/u') < 2
                   or pub_stop.get_subscription_count() < n_sub + 1):
                if time.monotonic() > deadline:
                    print('ring: not connected', file=sys.stderr, flush=True)
                    return 1
                ex.spin_once(timeout_sec=0.05)
            send()
        while not state['done'] and rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
            if args.role == 'plant' and time.monotonic() - ring['sent'] > 1.0:
                send()  # lost while discovery was still matching the others: again
        if args.role == 'plant':
            pub_stop.publish(Empty())
            time.sleep(0.3)
    except KeyboardInterrupt:
        pass
    finally:
        ex.shutdown() if hasattr(ex, 'shutdown') else None
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
