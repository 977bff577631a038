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
Run the fault suite and print its table: probe, expected, observed, ok.

    python3 dev.py exec python tools/fault_table.py [--fast] [--area AREA ...] [--markdown]

``--fast`` skips the probes that start real processes. Exit code 1 when any probe did
not observe its safe outcome, 0 otherwise.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'test'))
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--fast', action='store_true', help='skip probes that start processes')
    ap.add_argument('--area', action='append', help='only this area (repeatable)')
    ap.add_argument('--markdown', action='store_true', help='print a Markdown table')
    args = ap.parse_args(argv)
    from faults import load_all, Outcome
    rows, failed = [], 0
    for p in load_all():
        if args.fast and p.processes or args.area and p.area not in args.area:
            continue
        t0 = time.monotonic()
        with tempfile.TemporaryDirectory(prefix='fault-') as d:
            try:
                out = p.run(Path(d))
            except Exception as e:   # a probe that raises has not observed its outcome
                out = Outcome(False, f'probe raised {type(e).__name__}: {e}'[:200])
        failed += not out.ok
        rows.append((p.id, p.expected, out.observed, 'ok' if out.ok else 'FAIL',
                     f'{time.monotonic() - t0:.1f}'))
        if not args.markdown:
            print(f'{rows[-1][3]:4}  {p.id:38}  {out.observed}', flush=True)
    if args.markdown:
        print('| probe | expected | observed | ok | s |\n|---|---|---|---|---|')
        for r in rows:
            print('| ' + ' | '.join(c.replace('|', '\\|') for c in r) + ' |')
    print(f'{len(rows) - failed} of {len(rows)} probes observed their safe outcome')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
