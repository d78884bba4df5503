"""The package's import-time setting: NumPy's huge-page advice off unless the user chose."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = "import usn_drake, numpy; print(numpy._core.multiarray._get_madvise_hugepage())"


NUMPY_FIRST = "import numpy, usn_drake; print(numpy._core.multiarray._get_madvise_hugepage())"


def _probe(env_value: str | None, probe: str = PROBE) -> str:
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if env_value is not None:
        env["NUMPY_MADVISE_HUGEPAGE"] = env_value
    return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_importing_the_package_first_turns_numpy_huge_page_advice_off():
    assert _probe(None) == "False"


def test_a_user_setting_wins():
    assert _probe("1") == "True"


def test_a_script_that_imported_numpy_first_gets_the_same_setting():
    """NumPy read the environment before the package could set it: the runtime switch stands in."""
    assert _probe(None, NUMPY_FIRST) == "False"
    assert _probe("1", NUMPY_FIRST) == "True"
