"""Regenerate requirements.txt: the exact resolution of requirements.in, one pin a line.

Run with the venv's Python: ``.venv/bin/python scripts/pin_requirements.py``.
"""

import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXTRAS = {'ros-jazzy-rclpy': '[fastrtps]'}

with tempfile.TemporaryDirectory() as tmp:
    report = pathlib.Path(tmp) / 'report.json'
    subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet', '--dry-run',
                    '--ignore-installed', '--report', str(report),
                    '-r', str(ROOT / 'requirements.in')], check=True)
    items = json.loads(report.read_text())['install']
pins = sorted((i['metadata']['name'], i['metadata']['version']) for i in items)
lines = ['# Exact resolution of requirements.in (Python 3.11, x86_64).',
         '# Regenerate: .venv/bin/python scripts/pin_requirements.py']
lines += [f'{name}{EXTRAS.get(name, "")}=={version}' for name, version in pins]
(ROOT / 'requirements.txt').write_text('\n'.join(lines) + '\n')
print(f'{len(pins)} pins written to requirements.txt')
