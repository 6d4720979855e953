"""The /proc reader: command lines and process trees, on processes this test starts itself."""

from __future__ import annotations

import os
import subprocess
import sys

from bnash.runtime import procfs


def test_a_grandchild_is_found_below_its_root_with_its_command_line() -> None:
    # A child shell that starts a sleeping grandchild: both must be found below this process.
    child = subprocess.Popen(["sh", "-c", f"{sys.executable} -c 'import time; time.sleep(30)' & wait"])
    try:
        for _ in range(100):
            below = procfs.with_descendants({os.getpid()}) - {os.getpid()}
            grandchildren = [p for p in below if p != child.pid and "time.sleep(30)" in procfs.cmdline(p)]
            if grandchildren:
                break
            subprocess.run(["sleep", "0.05"])
        assert child.pid in below and grandchildren
        assert child.pid not in procfs.with_descendants({grandchildren[0]})  # below, never above
    finally:
        subprocess.run(["pkill", "-P", str(child.pid)])
        child.kill()
        child.wait()
    assert procfs.cmdline(child.pid) == ""  # gone: nothing to read
