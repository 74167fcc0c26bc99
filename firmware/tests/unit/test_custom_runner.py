"""PlatformIO test runner (`test_framework = custom`) for the core's unit tests (firmware/tests/check.h).

`pio test -e native` builds test_core/ with the core, runs the program, and this runner turns its
output into PlatformIO test cases: a `PASS name` / `FAIL name` line per test, the failed checks
printed before their FAIL line, and `N tests, M failed checks` at the end.
"""

from __future__ import annotations

import re

try:
    from platformio.public import TestCase, TestRunnerBase, TestStatus
except ImportError:  # loaded by the project's pytest, which checks parse_line on the real output
    TestRunnerBase = object

RESULT_RE = re.compile(r"^(PASS|FAIL) (\S.*)$")
SUMMARY_RE = re.compile(r"^(\d+) tests, (\d+) failed checks$")


def parse_line(line: str) -> tuple[str, str] | None:
    """('PASS'|'FAIL', test name) for a result line, ('END', summary) for the last line, else None."""
    text = line.strip()
    if m := RESULT_RE.match(text):
        return m.group(1), m.group(2)
    if SUMMARY_RE.match(text):
        return "END", text
    return None


class CustomTestRunner(TestRunnerBase):  # type: ignore[misc, valid-type]
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._details: list[str] = []

    def on_testing_line_output(self, line):
        if self.options.verbose:
            print(line, end="")
        parsed = parse_line(line)
        if parsed is None:
            if line.strip():
                self._details.append(line.strip())  # a failed CHECK, reported with its test
            return
        kind, text = parsed
        if kind == "END":
            self.test_suite.on_finish()
            return
        status = TestStatus.PASSED if kind == "PASS" else TestStatus.FAILED
        details, self._details = self._details, []
        case = TestCase(name=text, status=status, message="; ".join(details) or None, stdout="\n".join(details))
        self.test_suite.add_case(case)
        if not self.options.verbose:
            print(case.humanize())
