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
Regenerate the small recorded run kept in ``bags/sample/``.

It runs the node graph (bringup: every node its own process, lockstep) on the square, on
the mechanics plant with measured stiffness and 0.05 mm tip noise, and replaces
``bags/sample/`` with the new run directory (MCAP, metadata.yaml, params.yaml, logs/; about
0.9 MB). test_sample_bag fails while the sample lacks a parameter of the table: run this.

    python3 dev.py exec python tools/make_sample_bag.py
"""
from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]
DEST = ROOT / 'bags' / 'sample'
ARGS = ['--path', 'square', '--plant', 'mechanics', '--estimate-stiffness',
        '--tip-noise', '5e-5']


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, '-m', 'continuum_control.bringup', *ARGS, '--out', tmp]
        print('running:', ' '.join(cmd), flush=True)
        code = subprocess.call(cmd, cwd=ROOT)
        if code != 0:
            print(f'bringup failed (exit {code}); bags/sample left as it was', file=sys.stderr)
            return code
        bags = [p for p in Path(tmp).iterdir() if (p / 'metadata.yaml').exists()]
        if len(bags) != 1:
            print(f'expected one bag, found {len(bags)}', file=sys.stderr)
            return 1
        if DEST.exists():
            shutil.rmtree(DEST)
        shutil.copytree(bags[0], DEST)
        # the bag's files keep the run name; metadata.yaml refers to them by that name
    size = sum(f.stat().st_size for f in DEST.iterdir())
    names = ', '.join(sorted(f.name for f in DEST.iterdir()))
    print(f'bags/sample: {size / 1e6:.2f} MB ({names})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
