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

"""Topic names: recorded (absolute) names against the names of the topic table."""
from __future__ import annotations

from typing import Callable, Iterable, Mapping, Sequence

from .. import topics as topic_table


def namespace(recorded: Iterable[str]) -> str:
    table = sorted((t.name for t in topic_table.TOPICS if not t.name.startswith('/')),
                   key=len, reverse=True)
    votes: dict[str, int] = {}
    for rec in recorded:
        for name in table:
            if rec.endswith('/' + name):
                ns = rec[:-len(name) - 1]
                votes[ns] = votes.get(ns, 0) + 1
                break
    if not votes:
        return ''
    return max(sorted(votes), key=lambda ns: (votes[ns], -len(ns)))


def resolve(name: str, recorded: Iterable[str], ns: str) -> str | None:
    rec = set(recorded)
    if name.startswith('/'):
        return name if name in rec else None
    for cand in (f'{ns}/{name}', f'/{name}'):
        if cand in rec:
            return cand
    return None


def table_name(rec: str) -> str | None:
    """Return the topic-table name a recorded name stands for (``topics.entry``)."""
    t = topic_table.entry(rec)
    return None if t is None else t.name.lstrip('/')


def matches(rec: str, spec: str) -> bool:
    """Return whether a recorded topic name matches a requested one (absolute, or a table name)."""
    if spec.startswith('/'):
        return rec == spec
    table = table_name(rec)
    if table is not None:
        return table == spec
    return rec == '/' + spec or rec.endswith('/' + spec)


def wanted(topics: Iterable[str] | None) -> Callable[[str], bool]:
    if topics is None:
        return lambda name: True
    names = list(topics)
    return lambda rec: any(matches(rec, n) for n in names)


def field_filter(fields: Mapping[str, Sequence[str]] | None, rec: str
                 ) -> Callable[[str], bool] | None:
    if not fields:
        return None
    from fnmatch import fnmatchcase

    for spec, patterns in fields.items():
        if matches(rec, spec):
            pats = list(patterns)
            return lambda key: any(fnmatchcase(key, p) for p in pats)
    return None
