"""Print one summary of every pytest JUnit report under a build directory.

The last line has the plain form ``N passed, F failed, S skipped`` that CI reads; the
exit status is 1 when any test failed or errored, or when no report was found.
"""

import pathlib
import sys
import xml.etree.ElementTree as ET


def count(report: pathlib.Path) -> tuple[int, int, int, int]:
    """Return (tests, failures, errors, skipped) of one JUnit XML file."""
    root = ET.parse(report).getroot()
    suites = [root] if root.tag == 'testsuite' else root.findall('testsuite')
    totals = [0, 0, 0, 0]
    for suite in suites:
        for i, key in enumerate(('tests', 'failures', 'errors', 'skipped')):
            totals[i] += int(suite.get(key, 0))
    return tuple(totals)


def main(build: pathlib.Path) -> int:
    """Print per-report counts and the total; return the exit status."""
    reports = sorted(build.glob('*/pytest.xml'))
    if not reports:
        print('test summary: no pytest reports found under', build)
        print('0 passed, 1 failed')
        return 1
    passed = failed = skipped = 0
    for report in reports:
        tests, failures, errors, skips = count(report)
        ok = tests - failures - errors - skips
        print(f'  {report.parent.name:<18} {ok:4d} passed {failures + errors:4d} failed '
              f'{skips:4d} skipped')
        passed += ok
        failed += failures + errors
        skipped += skips
    print(f'{passed} passed, {failed} failed, {skipped} skipped')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main(pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else 'build')))
