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
The test suite's one look at /proc (Linux).

It tells which processes a run started, whether they are still the same processes, what is below
a PID and what a process has mapped. Used by the bringup, launch and signal tests and the process
fault probes.
"""
from __future__ import annotations

import os
from pathlib import Path


def start_time(pid: int) -> str | None:
    """
    Return the start time of ``pid`` (clock ticks since boot, as /proc says it).

    Return None when it is gone or a zombie. With the PID it names one process, never a recycled
    PID.
    """
    try:
        data = Path(f'/proc/{pid}/stat').read_bytes()
    except OSError:
        return None
    rest = data[data.rfind(b')') + 2:].split()
    if rest[0] == b'Z':
        return None
    return rest[19].decode()


def processes_using(text: str) -> dict[int, str]:
    """
    Return the live processes (not this one) whose command line mentions ``text``.

    ``text`` is e.g. the run's params file; the result maps PID -> start time.
    """
    out = {}
    for d in Path('/proc').iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if text in cmd:
            start = start_time(int(d.name))
            if start is not None:
                out[int(d.name)] = start
    return out


def alive(pids: dict[int, str]) -> dict[int, str]:
    """Return the processes of ``pids`` (PID -> start time) still running (same start time)."""
    return {p: s for p, s in pids.items() if start_time(p) == s}


def descendants(pid: int) -> list[int]:
    """Return the processes below ``pid``."""
    children: dict[int, list[int]] = {}
    for d in Path('/proc').iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / 'stat').read_bytes()
        except OSError:
            continue
        ppid = int(stat[stat.rfind(b')') + 2:].split()[1])
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        kids = children.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def maps(pid: int) -> str | None:
    """Return the memory map of ``pid`` (/proc/PID/maps), None when it is gone."""
    try:
        return Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return None


def cmdline(pid: int) -> list[str] | None:
    """Return the command line of ``pid`` (its words), None when it is gone."""
    try:
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return None
    return [a.decode(errors='replace') for a in argv if a]
