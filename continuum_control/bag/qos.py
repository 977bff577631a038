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

"""Offered QoS profiles in rosbag2's metadata form (version 9)."""
from __future__ import annotations

from typing import Any

from .. import topics as topic_table

INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE, as rosbag2 Jazzy writes it


def _duration(ns: int) -> dict[str, int]:
    ns = int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_dict(*, reliability: str = 'reliable', durability: str = 'volatile',
             history: str = 'keep_last', depth: int = 100, liveliness: str = 'automatic',
             deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
             liveliness_lease_ns: int = INFINITE_NS,
             avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """
    One offered QoS profile as rosbag2 (metadata version 9) writes it.

    Policies are lower-case names (``reliable``, ``best_effort``, ``transient_local``,
    ``volatile``, ``keep_last``, ``unknown`` ...); durations in ns (default: infinite).
    """
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _duration(liveliness_lease_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_dict_from_profile(profile: Any) -> dict[str, Any]:
    """:func:`qos_dict` of an rclpy ``QoSProfile`` (e.g. a discovered publisher's)."""
    def name(policy: Any) -> str:
        return getattr(policy, 'name', str(policy)).lower()

    def ns(d: Any) -> int:
        v = int(getattr(d, 'nanoseconds', 0))
        return INFINITE_NS if v <= 0 else v

    return qos_dict(reliability=name(profile.reliability), durability=name(profile.durability),
                    history=name(profile.history), depth=int(profile.depth),
                    liveliness=name(profile.liveliness), deadline_ns=ns(profile.deadline),
                    lifespan_ns=ns(profile.lifespan),
                    liveliness_lease_ns=ns(profile.liveliness_lease_duration),
                    avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def table_qos_dict(kind: str) -> dict[str, Any]:
    """:func:`qos_dict` of a topic-table QoS kind (what our publishers offer)."""
    if kind not in topic_table.QOS_DEPTH:
        raise ValueError(f'unknown QoS kind {kind!r}')
    return qos_dict(durability=topic_table.QOS_DURABILITY[kind],
                    depth=topic_table.QOS_DEPTH[kind])
