"""Importing the package changes nothing; the command turns NumPy's huge-page advice off unless the
user chose, here and in the processes it starts."""

from __future__ import annotations

import os
import subprocess
import sys

GET = "numpy._core.multiarray._get_madvise_hugepage()"
IMPORT_ONLY = f"import os, numpy, usn_drake; print({GET}, os.environ.get('NUMPY_MADVISE_HUGEPAGE'))"
APPLIED = ("import numpy; from usn_drake.process_settings import apply_process_settings; "
           f"apply_process_settings(); print({GET})")
CHILD = ("import subprocess, sys; from usn_drake.process_settings import apply_process_settings; "
         "apply_process_settings(); "
         f"print(subprocess.run([sys.executable, '-c', 'import numpy; print({GET})'], capture_output=True, "
         "text=True).stdout.strip())")
COMMAND = ("import numpy, usn_drake.cli as cli; cli.main(['objects']); "
           f"print({GET}, file=__import__('sys').stderr)")


def _probe(code: str, env_value: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if env_value is not None:
        env["NUMPY_MADVISE_HUGEPAGE"] = env_value
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)


def test_importing_the_package_changes_nothing():
    # NumPy's default advice (on for a kernel that has it) and no environment variable set.
    default = _probe(f"import numpy; print({GET})").stdout.strip()
    assert _probe(IMPORT_ONLY).stdout.split() == [default, "None"]


def test_the_settings_turn_the_advice_off_here_and_in_children():
    assert _probe(APPLIED).stdout.strip() == "False"
    assert _probe(CHILD).stdout.strip() == "False"


def test_a_user_setting_wins():
    assert _probe(APPLIED, "1").stdout.strip() == "True"
    assert _probe(CHILD, "1").stdout.strip() == "True"


def test_the_command_applies_them():
    assert _probe(COMMAND).stderr.strip().splitlines()[-1] == "False"
