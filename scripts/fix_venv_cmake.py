"""Point the ROS wheels' exported CMake files at this machine's Python.

The ros-jazzy-* wheels are built on a manylinux image and their exported CMake files
under ``<venv>/share/**/cmake/*.cmake`` name that image's Python include directory and
numpy include directory. CMake's generate step fails on those paths, so rewrite them to
the local ones. Only files inside the given venv are touched; running it again is a no-op.
"""

import pathlib
import sys
import sysconfig

import numpy

BUILD_PREFIX = '/opt/python/cp311-cp311'
REPLACEMENTS = (
    (BUILD_PREFIX + '/lib/python3.11/site-packages/numpy/_core/include', numpy.get_include()),
    (BUILD_PREFIX + '/include/python3.11', sysconfig.get_paths()['include']),
)


def fix(venv: pathlib.Path) -> int:
    """Rewrite the build machine's paths in the venv's CMake files; return files changed."""
    changed = 0
    for path in sorted((venv / 'share').glob('**/cmake/*.cmake')):
        text = path.read_text()
        new = text
        for old, local in REPLACEMENTS:
            new = new.replace(old, local)
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


if __name__ == '__main__':
    venv = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix).resolve()
    n = fix(venv)
    print(f'setup: CMake path fix-up: {n} file(s) rewritten under {venv}/share')
