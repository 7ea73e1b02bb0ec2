"""The code's shape cannot grow back (issue 20): no function in parallax_addon/api/ above cyclomatic
complexity 15 (ruff's C901, the count `make lint` applies repo-wide at pyproject.toml's limit)."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUFF = os.path.join(os.path.dirname(sys.executable), "ruff")
API_MAX_COMPLEXITY = 15


def test_no_api_function_above_complexity_15():
    proc = subprocess.run(
        [
            RUFF,
            "check",
            "--select",
            "C901",
            "--output-format",
            "concise",
            "--config",
            "lint.mccabe.max-complexity={}".format(API_MAX_COMPLEXITY),
            "parallax_addon/api",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, "functions in api/ above complexity {}:\n{}".format(API_MAX_COMPLEXITY, proc.stdout)
