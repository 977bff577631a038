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
What the nodes of a recorded run dropped (issue #9): per node, from the bag.

The controller and the estimator say it on their statuses (``rejected`` /
``rejected_last``, the controller also ``qp_resets``, both ``intruders``: keys of
:mod:`continuum_control.wire`); the plant and the trajectory, which have no status, in
their latched ``<node>/config`` report (``rejected``, ``rejected_last``, ``dropped`` and
``intruders``: :mod:`continuum_control.nodes.config`). The counts are running totals of
the node's process, so the last value recorded is the run's (of the last process: a node
restarted by the bringup counts from zero again, the run's notes say when). Of the
statuses, the last one of the instance the node's last report announces is read (a stray
status with another instance does not speak for the node); without a report, or in a bag
whose statuses have no instance, the last one.

:func:`node_rejections` gives the numbers per node (only nodes with something: a clean
run gives ``{}``), :func:`rejection_notes` one note line per such node, e.g.
``controller rejected 3 input(s): tip_jump=2, tip_workspace=1 (last: tip: ...)``.
"""
from __future__ import annotations

from typing import Any

import yaml

from .. import topics as topic_table
from .. import wire
from ..core.gates import decode_counts

#: the nodes, in the order of the notes; which of them has a status topic
NODES = ('controller', 'jacobian_estimator', 'plant', 'trajectory')
STATUS_TOPICS = {'controller': 'controller/status',
                 'jacobian_estimator': 'jacobian_estimator/status'}
#: the keys read of each status (those of the wire protocol: no qp_resets on the
#: estimator's)
STATUS_KEYS = {t: tuple(k for k in ('rejected', 'rejected_last', 'qp_resets', 'intruders')
                        if k in keys)
               for t, keys in (('controller/status', wire.CONTROLLER_KEYS),
                               ('jacobian_estimator/status', wire.ESTIMATOR_KEYS))}
#: a recorded text is cut to this many characters in a note (a stray may send anything)
TEXT_MAX = 200


def _cut(text: str) -> str:
    text = ' '.join(str(text).split())
    return text if len(text) <= TEXT_MAX else text[:TEXT_MAX - 3] + '...'


def parse_report(text: str) -> dict | None:
    """
    Return the mapping of a ``<node>/config`` report.

    None when the text is not one; the analysis reads it without rclpy, hence not
    ``nodes.config.parse_report``.
    """
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return doc if isinstance(doc, dict) else None


def last_report(bag: Any, node: str) -> dict | None:
    """Return the last readable ``<node>/config`` report of ``bag`` (None: none recorded)."""
    s = bag.get(topic_table.config_topic(node))
    col = None if s is None else s.strings.get('data')
    if col is None:
        return None
    for text in reversed(list(col)):
        doc = parse_report(text) if isinstance(text, str) else None
        if doc is not None:
            return doc
    return None


def last_status(bag: Any, topic: str, instance: str = '') -> dict[str, str] | None:
    """
    Return ``{key: text}`` of the last status on ``topic`` of ``instance``.

    The instance is the one the owner announces; with '' or for statuses without instances, the
    last status is taken. Returns None when there is none (no status recorded, or none of that
    instance).
    """
    s = bag.get(topic)
    if s is None or not len(s) or s.values is None:
        return None
    row = len(s) - 1
    inst = s.value_text('instance') if instance else None
    if inst is not None:
        rows = [i for i, v in enumerate(inst) if v == instance]
        if not rows:
            return None
        row = rows[-1]
    out = {}
    for key in STATUS_KEYS[topic]:
        col = s.value_text(key)
        if col is not None and col[row] is not None:
            out[key] = col[row]
    return out


def _counts(text: Any, what: str, bad: list[str]) -> dict[str, int]:
    if not text:
        return {}
    try:
        return {k: n for k, n in decode_counts(str(text)).items() if n > 0}
    except ValueError:
        bad.append(f'{what} unreadable ({_cut(text)!r})')
        return {}


def _intruders(*texts: Any) -> list[str]:
    return sorted({p.strip() for t in texts if t for p in str(t).split(',') if p.strip()})


def node_rejections(bag: Any) -> dict[str, dict]:
    """
    Return, per node with something to say, what it rejected and dropped.

    Each node's entry holds ``rejected`` ({gate: count}), ``rejected_last``, ``dropped`` ({topic:
    count}: every message dropped, plant and trajectory), ``qp_resets`` (controller), ``intruders``
    (sorted ``node@topic``) and ``unreadable`` (values that are no counts); see the module
    docstring.
    """
    out: dict[str, dict] = {}
    for node in NODES:
        report = last_report(bag, node) or {}
        status: dict[str, str] = {}
        if node in STATUS_TOPICS:
            status = last_status(bag, STATUS_TOPICS[node],
                                 str(report.get('instance') or '')) or {}
        src = status if node in STATUS_TOPICS else report
        bad: list[str] = []
        rejected = _counts(src.get('rejected'), 'rejected', bad)
        dropped = _counts(report.get('dropped'), 'dropped', bad)
        try:
            resets = int(status.get('qp_resets') or 0)
        except ValueError:
            bad.append(f'qp_resets unreadable ({_cut(status["qp_resets"])!r})')
            resets = 0
        entry = {
            'rejected': rejected,
            'rejected_last': _cut(src.get('rejected_last') or '') if rejected else '',
            'dropped': dropped, 'qp_resets': max(resets, 0),
            'intruders': _intruders(status.get('intruders'), report.get('intruders')),
            'unreadable': bad}
        if any(entry.values()):
            out[node] = entry
    return out


def _join(counts: dict[str, int]) -> str:
    return ', '.join(f'{k}={n}' for k, n in sorted(counts.items()))


def rejection_notes(rejections: dict[str, dict]) -> list[str]:
    """One note line per node of :func:`node_rejections`."""
    lines = []
    for node, e in rejections.items():
        parts = []
        if e['rejected']:
            what = 'refused {} command(s)' if node == 'plant' else 'rejected {} input(s)'
            part = f'{what.format(sum(e["rejected"].values()))}: {_join(e["rejected"])}'
            if e['rejected_last']:
                part += f' (last: {e["rejected_last"]})'
            parts.append(part)
        if e['dropped']:
            parts.append(f'dropped {sum(e["dropped"].values())} message(s) in all: '
                         f'{_join(e["dropped"])}')
        if e['qp_resets']:
            parts.append(f'set OSQP up again {e["qp_resets"]} time(s)')
        if e['intruders']:
            parts.append(f'saw intruders on the inputs: {_cut(", ".join(e["intruders"]))}')
        parts += e['unreadable']
        lines.append(f'{node} ' + '; '.join(parts))
    return lines
